"""Moving-object mask metrics: precision, recall and IoU of ``M_dynamic`` (docs/evaluation.md, moving-object masks).

Where ground-truth moving-object masks exist (the synthetic scenes), a predicted binary mask is
compared with them pixel by pixel. Masks may be numpy arrays or torch tensors of any dtype and
shape (the two of a pair must have the same shape); a nonzero value means "moving".

Ratios whose denominator is zero are undefined and returned as NaN: precision when nothing is
predicted moving, recall when nothing is truly moving, IoU when both masks are empty.

Example:
    >>> import numpy as np
    >>> mask_metrics(np.array([1, 1, 0, 0]), np.array([1, 0, 1, 0]))["iou"]
    0.3333333333333333
"""

from __future__ import annotations

import math

import numpy as np
import torch

MASK_METRIC_NAMES = ("precision", "recall", "iou", "true_positive", "false_positive", "false_negative")


def _as_binary(value, name: str) -> np.ndarray:
    """Returns ``value`` (array or tensor) as a numpy bool array, nonzero = True."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    elif not isinstance(value, np.ndarray):
        raise TypeError(f"{name}: expected a numpy array or torch tensor, got {type(value).__name__}")
    return value != 0


def _confusion_counts(pred_mask, true_mask) -> tuple[int, int, int]:
    """Checks a pair of masks and returns their (true positive, false positive, false negative)."""
    pred = _as_binary(pred_mask, "pred_mask")
    true = _as_binary(true_mask, "true_mask")
    if pred.shape != true.shape:
        raise ValueError(f"pred_mask: expected shape {tuple(true.shape)} (that of true_mask), got {tuple(pred.shape)}")
    true_positive = int(np.count_nonzero(pred & true))
    false_positive = int(np.count_nonzero(pred & ~true))
    false_negative = int(np.count_nonzero(~pred & true))
    return true_positive, false_positive, false_negative


def _ratio(numerator: int, denominator: int) -> float:
    return numerator / denominator if denominator > 0 else math.nan


def _metrics_of_counts(true_positive: int, false_positive: int, false_negative: int) -> dict:
    return {
        "precision": _ratio(true_positive, true_positive + false_positive),
        "recall": _ratio(true_positive, true_positive + false_negative),
        "iou": _ratio(true_positive, true_positive + false_positive + false_negative),
        "true_positive": true_positive,
        "false_positive": false_positive,
        "false_negative": false_negative,
    }


def mask_metrics(pred_mask, true_mask) -> dict:
    """Precision, recall and IoU of a predicted binary mask against the true one.

    ``precision = TP / (TP + FP)``, ``recall = TP / (TP + FN)``, ``iou = TP / (TP + FP + FN)``,
    counted over all elements; a ratio with a zero denominator is NaN.

    Args:
        pred_mask: predicted mask, any shape (e.g. ``(B, 1, H, W)``), nonzero = moving.
        true_mask: true mask, same shape, nonzero = moving.

    Returns:
        ``{"precision", "recall", "iou"}`` as floats and ``{"true_positive", "false_positive",
        "false_negative"}`` as int pixel counts (keys :data:`MASK_METRIC_NAMES`).

    Raises:
        ValueError: if the shapes differ.
        TypeError: if a mask is not an array or tensor.
    """
    return _metrics_of_counts(*_confusion_counts(pred_mask, true_mask))


class MaskMetricAccumulator:
    """Mask metrics micro-averaged over images: counts are summed over all pixels of all images.

    Example:
        >>> accumulator = MaskMetricAccumulator()
        >>> for pred, true in batches:             # doctest: +SKIP
        ...     accumulator.add(pred, true)
        >>> accumulator.result()["iou"]            # doctest: +SKIP
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forgets every mask added so far."""
        self._true_positive = 0
        self._false_positive = 0
        self._false_negative = 0

    def add(self, pred, true) -> None:
        """Adds a pair of masks (any shape, the same for both; nonzero = moving).

        Raises:
            ValueError: if the shapes differ.
        """
        true_positive, false_positive, false_negative = _confusion_counts(pred, true)
        self._true_positive += true_positive
        self._false_positive += false_positive
        self._false_negative += false_negative

    def result(self) -> dict:
        """The keys of :func:`mask_metrics` from the summed counts (NaN ratios when undefined)."""
        return _metrics_of_counts(self._true_positive, self._false_positive, self._false_negative)
