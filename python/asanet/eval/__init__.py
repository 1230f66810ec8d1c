"""Evaluation: depth, odometry and moving-object mask metrics (docs/evaluation.md)."""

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
