"""Metrics: depth, moving-object masks and ego-motion direction (docs/evaluation.md).

The leaf of the package: numpy and torch only, no other asanet module, so that training,
evaluation and the demo all judge their networks with the same functions (as ``kornia.metrics``,
as Monodepth2's ``compute_depth_errors`` serves both its trainer and its evaluation).

- :mod:`~asanet.metrics.depth`: Monodepth2's seven depth errors, the Garg crop, per-image median
  scaling, and an accumulator over a data set;
- :mod:`~asanet.metrics.masks`: precision, recall and IoU of a predicted moving-object mask;
- :mod:`~asanet.metrics.motion`: translation direction cosine and rotation angle of ego-motion.
"""

from .depth import (
    DEPTH_METRIC_NAMES,
    DepthMetricAccumulator,
    compute_depth_errors,
    garg_crop_mask,
    image_depth_metrics,
)
from .masks import MASK_METRIC_NAMES, MaskMetricAccumulator, mask_metrics
from .motion import rotation_angle_error, translation_direction_cosine

__all__ = [
    "DEPTH_METRIC_NAMES",
    "MASK_METRIC_NAMES",
    "DepthMetricAccumulator",
    "MaskMetricAccumulator",
    "compute_depth_errors",
    "garg_crop_mask",
    "image_depth_metrics",
    "mask_metrics",
    "rotation_angle_error",
    "translation_direction_cosine",
]
