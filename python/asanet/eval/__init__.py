"""Evaluation: depth, odometry and moving-object mask metrics, and trained models at work
(docs/evaluation.md).

- metric functions: :mod:`~asanet.eval.depth`, :mod:`~asanet.eval.masks`, :mod:`~asanet.eval.motion`;
- a checkpoint's networks for inference: :func:`load_model` / :class:`TrainedModel`;
- protocols: :func:`evaluate_kitti_depth` (Eigen split), :func:`evaluate_odometry` (a sequence,
  with :func:`snippet_ate`, Monodepth2's 5-frame ATE);
- :mod:`~asanet.eval.export` (``torch.export``), :mod:`~asanet.eval.pictures` (colour maps, grids).
"""

from .depth import (
    DEPTH_METRIC_NAMES,
    DepthMetricAccumulator,
    compute_depth_errors,
    garg_crop_mask,
    image_depth_metrics,
)
from .kitti_depth import evaluate_kitti_depth
from .masks import MASK_METRIC_NAMES, MaskMetricAccumulator, mask_metrics
from .model import TrainedModel, load_model
from .motion import rotation_angle_error, translation_direction_cosine
from .odometry import evaluate_odometry, snippet_ate

__all__ = [
    "DEPTH_METRIC_NAMES",
    "MASK_METRIC_NAMES",
    "DepthMetricAccumulator",
    "MaskMetricAccumulator",
    "TrainedModel",
    "compute_depth_errors",
    "evaluate_kitti_depth",
    "evaluate_odometry",
    "garg_crop_mask",
    "image_depth_metrics",
    "load_model",
    "mask_metrics",
    "rotation_angle_error",
    "snippet_ate",
    "translation_direction_cosine",
]
