"""Evaluation: trained models at work on the published protocols (docs/evaluation.md).

- a checkpoint's networks for inference: :func:`load_model` / :class:`TrainedModel`;
- protocols: :func:`evaluate_kitti_depth` (Eigen split), :func:`evaluate_odometry` (a sequence,
  with :func:`snippet_ate`, Monodepth2's 5-frame ATE);
- :mod:`~asanet.eval.export` (``torch.export``), :mod:`~asanet.eval.pictures` (colour maps, grids).

The metrics themselves are :mod:`asanet.metrics`, shared with training.
"""

from .kitti_depth import evaluate_kitti_depth
from .model import TrainedModel, load_model
from .odometry import evaluate_odometry, snippet_ate

__all__ = [
    "TrainedModel",
    "evaluate_kitti_depth",
    "evaluate_odometry",
    "load_model",
    "snippet_ate",
]
