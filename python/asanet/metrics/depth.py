"""Monocular depth metrics on the KITTI Eigen split (docs/evaluation.md, depth).

The formulas, the valid-pixel mask, the Garg crop, per-image median scaling and the clamp are
those of Monodepth2's ``evaluate_depth.py``: an image's metrics are computed over its valid
pixels, then averaged over images (not over pixels). Depth is in metres; a ground-truth depth of
0 means "no measurement". All computation is float64 numpy and not differentiable; inputs may be
numpy arrays or torch tensors (detached and moved to the CPU).

Example:
    >>> import numpy as np
    >>> gt = np.full((4, 6), 10.0)
    >>> metrics, ratio = image_depth_metrics(gt / 2.0, gt)   # prediction off by a scale of 2
    >>> round(metrics["abs_rel"], 12), ratio
    (0.0, 2.0)
"""

from __future__ import annotations

import math

import numpy as np
import torch

DEPTH_METRIC_NAMES = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")

# Garg et al. crop as fractions of the image height (rows) and width (columns), from Monodepth2.
_GARG_CROP_FRACTIONS = (0.40810811, 0.99189189, 0.03594771, 0.96405229)


def _as_float64(value, name: str) -> np.ndarray:
    """Returns ``value`` (array or tensor) as a float64 numpy array; names ``name`` on error."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    elif not isinstance(value, np.ndarray):
        raise TypeError(f"{name}: expected a numpy array or torch tensor, got {type(value).__name__}")
    if not (np.issubdtype(value.dtype, np.floating) or np.issubdtype(value.dtype, np.integer)):
        raise TypeError(f"{name}: expected a real numeric dtype, got {value.dtype}")
    return value.astype(np.float64, copy=False)


def _as_bool(value, name: str) -> np.ndarray:
    """Returns a boolean ``value`` (array or tensor) as a numpy bool array."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    elif not isinstance(value, np.ndarray):
        raise TypeError(f"{name}: expected a numpy array or torch tensor, got {type(value).__name__}")
    if value.dtype != np.bool_:
        raise TypeError(f"{name}: expected dtype bool, got {value.dtype}")
    return value


def compute_depth_errors(gt, pred) -> dict[str, float]:
    """Depth error metrics of Monodepth2's ``compute_errors`` over a set of valid pixels.

    With ``thresh = max(gt / pred, pred / gt)``:

    * ``abs_rel  = mean(|gt - pred| / gt)``
    * ``sq_rel   = mean((gt - pred)^2 / gt)``
    * ``rmse     = sqrt(mean((gt - pred)^2))``                  (metres)
    * ``rmse_log = sqrt(mean((log gt - log pred)^2))``
    * ``a1, a2, a3 = mean(thresh < 1.25), mean(thresh < 1.25^2), mean(thresh < 1.25^3)``

    Args:
        gt: ``(N,)`` true depth of the valid pixels, metres, positive. Array or tensor.
        pred: ``(N,)`` predicted depth of the same pixels, metres, positive (already scaled and
            clamped by the caller).

    Returns:
        ``{name: value}`` for every name of :data:`DEPTH_METRIC_NAMES`, Python floats computed in
        float64. Non-positive depths give inf/NaN, as in Monodepth2 (no check is made).

    Raises:
        ValueError: if an input is not 1-D, the shapes differ, or there are no pixels.
    """
    gt = _as_float64(gt, "gt")
    pred = _as_float64(pred, "pred")
    if gt.ndim != 1:
        raise ValueError(f"gt: expected shape (N,), got {tuple(gt.shape)}")
    if pred.shape != gt.shape:
        raise ValueError(f"pred: expected shape {tuple(gt.shape)} (that of gt), got {tuple(pred.shape)}")
    if gt.size == 0:
        raise ValueError("gt: expected at least one pixel, got 0")

    thresh = np.maximum(gt / pred, pred / gt)
    difference = gt - pred
    log_difference = np.log(gt) - np.log(pred)
    return {
        "abs_rel": float(np.mean(np.abs(difference) / gt)),
        "sq_rel": float(np.mean(difference**2 / gt)),
        "rmse": float(np.sqrt(np.mean(difference**2))),
        "rmse_log": float(np.sqrt(np.mean(log_difference**2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25**2)),
        "a3": float(np.mean(thresh < 1.25**3)),
    }


def garg_crop_mask(height: int, width: int) -> np.ndarray:
    """The Garg et al. evaluation crop, as Monodepth2's ``evaluate_depth`` builds it.

    Rows ``int(0.40810811 H)`` to ``int(0.99189189 H)`` and columns ``int(0.03594771 W)`` to
    ``int(0.96405229 W)`` (end exclusive) are inside. For KITTI's 375x1242 images that is rows
    153..370 and columns 44..1196.

    Args:
        height: image height H in pixels, positive.
        width: image width W in pixels, positive.

    Returns:
        ``(H, W)`` bool numpy array, True inside the crop.

    Raises:
        ValueError: if ``height`` or ``width`` is not a positive integer.
    """
    for name, value in (("height", height), ("width", width)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    top, bottom, left, right = _GARG_CROP_FRACTIONS
    # np.int32 truncation of the float products, exactly as Monodepth2.
    crop = np.array([top * height, bottom * height, left * width, right * width]).astype(np.int32)
    mask = np.zeros((int(height), int(width)), dtype=bool)
    mask[crop[0] : crop[1], crop[2] : crop[3]] = True
    return mask


def _check_range(min_depth: float, max_depth: float) -> None:
    if not (math.isfinite(min_depth) and min_depth > 0.0):
        raise ValueError(f"min_depth: expected a positive finite number, got {min_depth!r}")
    if not (math.isfinite(max_depth) and max_depth > min_depth):
        raise ValueError(f"max_depth: expected a finite number > min_depth={min_depth!r}, got {max_depth!r}")


def _like_ground_truth(array: np.ndarray, gt: np.ndarray, name: str, meaning: str) -> np.ndarray:
    """``array`` as ``(H, W)`` when it is ``(H, W)`` or ``(1, H, W)`` like ``gt``; else a ValueError."""
    squeezed = array[0] if array.ndim == 3 and array.shape[0] == 1 else array
    if squeezed.shape != gt.shape:
        raise ValueError(
            f"{name}: expected shape {tuple(gt.shape)} or {(1, *gt.shape)} ({meaning}), got {tuple(array.shape)}"
        )
    return squeezed


def _valid_pixels(
    pred_depth, gt_depth, mask, min_depth: float, max_depth: float, garg_crop: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Checks one image's inputs and returns its valid ``(pred, gt)`` pixels, each ``(N,)``."""
    gt = _as_float64(gt_depth, "gt_depth")
    if gt.ndim == 3 and gt.shape[0] == 1:
        gt = gt[0]
    if gt.ndim != 2:
        raise ValueError(f"gt_depth: expected shape (H, W) or (1, H, W), got {tuple(gt.shape)}")
    pred = _like_ground_truth(_as_float64(pred_depth, "pred_depth"), gt, "pred_depth",
                              "that of gt_depth; resize the prediction first")
    valid = (gt > min_depth) & (gt < max_depth)
    if mask is not None:
        valid &= _like_ground_truth(_as_bool(mask, "mask"), gt, "mask", "that of gt_depth")
    if garg_crop:
        valid &= garg_crop_mask(*gt.shape)
    return pred[valid], gt[valid]


def _metrics_of_valid(
    pred: np.ndarray, gt: np.ndarray, median_scaling: bool, min_depth: float, max_depth: float
) -> tuple[dict[str, float], float]:
    """Median scaling (optional), clamp and metrics of an image's valid pixels."""
    ratio = 1.0
    if median_scaling:
        median_pred = float(np.median(pred))
        if not (math.isfinite(median_pred) and median_pred > 0.0):
            raise ValueError(
                "pred_depth: expected a positive finite median over the valid pixels for median "
                f"scaling, got {median_pred!r}"
            )
        ratio = float(np.median(gt)) / median_pred
        pred = pred * ratio
    pred = np.clip(pred, min_depth, max_depth)
    return compute_depth_errors(gt, pred), ratio


def image_depth_metrics(
    pred_depth,
    gt_depth,
    mask=None,
    *,
    median_scaling: bool = True,
    min_depth: float = 1e-3,
    max_depth: float = 80.0,
    garg_crop: bool = False,
) -> tuple[dict[str, float], float] | None:
    """Depth metrics of one image, as Monodepth2's ``evaluate_depth`` (docs/evaluation.md, depth).

    Valid pixels are those with ``min_depth < gt_depth < max_depth``, inside ``mask`` if given,
    and inside the Garg crop (:func:`garg_crop_mask`) if ``garg_crop``. Over them, with median
    scaling the prediction is multiplied by ``ratio = median(gt) / median(pred)``; it is then
    clamped to ``[min_depth, max_depth]`` and :func:`compute_depth_errors` is applied.

    Args:
        pred_depth: ``(H, W)`` or ``(1, H, W)`` predicted depth, metres, at the ground truth's
            size. Array or tensor.
        gt_depth: ``(H, W)`` or ``(1, H, W)`` true depth, metres; 0 where not measured.
        mask: optional ``(H, W)`` or ``(1, H, W)`` bool selection of the pixels to evaluate
            (e.g. static or moving-object pixels).
        median_scaling: apply per-image median scaling (monocular evaluation).
        min_depth: lower bound of valid ground truth and of the clamp, metres, > 0.
        max_depth: upper bound of valid ground truth and of the clamp, metres.
        garg_crop: restrict to the Garg et al. crop.

    Returns:
        ``(metrics, ratio)``: ``metrics`` maps every name of :data:`DEPTH_METRIC_NAMES` to a
        float; ``ratio`` is the median-scaling factor applied (1.0 without median scaling).
        ``None`` when the image has no valid pixel.

    Raises:
        ValueError: on shapes that do not match, a bad depth range, or (median scaling) a
            non-positive median predicted depth over the valid pixels.
        TypeError: if an input is not an array/tensor, or ``mask`` is not bool.
    """
    _check_range(min_depth, max_depth)
    pred, gt = _valid_pixels(pred_depth, gt_depth, mask, min_depth, max_depth, garg_crop)
    if gt.size == 0:
        return None
    return _metrics_of_valid(pred, gt, median_scaling, min_depth, max_depth)


def _as_batch(value, name: str, expected: str) -> int:
    """Returns the batch size of a ``(B, 1, H, W)`` input (``(B, H, W)`` too for masks)."""
    if not isinstance(value, (np.ndarray, torch.Tensor)):
        raise TypeError(f"{name}: expected a numpy array or torch tensor, got {type(value).__name__}")
    shape = tuple(value.shape)
    ok = (len(shape) == 4 and shape[1] == 1) or (name == "mask" and len(shape) == 3)
    if not ok:
        raise ValueError(f"{name}: expected shape {expected}, got {shape}")
    return shape[0]


class DepthMetricAccumulator:
    """Per-image depth metrics over a data set, with and without median scaling (docs/evaluation.md, depth).

    Every image's metrics are computed with :func:`image_depth_metrics`, then averaged over the
    images (each image weighs the same, whatever its number of valid pixels). Images without a
    valid pixel are skipped and counted.

    Example:
        >>> accumulator = DepthMetricAccumulator(garg_crop=True)
        >>> for pred, gt in batches:                       # doctest: +SKIP
        ...     accumulator.add(pred, gt)                  # (B, 1, H, W) each
        >>> accumulator.result()["median_scaled"]["abs_rel"]   # doctest: +SKIP

    Args:
        min_depth: lower bound of valid ground truth and of the clamp, metres, > 0.
        max_depth: upper bound of valid ground truth and of the clamp, metres.
        garg_crop: restrict every image to the Garg et al. crop.
    """

    def __init__(self, min_depth: float = 1e-3, max_depth: float = 80.0, garg_crop: bool = False):
        _check_range(min_depth, max_depth)
        self.min_depth = float(min_depth)
        self.max_depth = float(max_depth)
        self.garg_crop = bool(garg_crop)
        self.reset()

    def reset(self) -> None:
        """Forgets every image added so far."""
        self._scaled: list[dict[str, float]] = []
        self._unscaled: list[dict[str, float]] = []
        self._ratios: list[float] = []
        self._skipped = 0

    def add(self, pred_depth, gt_depth, mask=None) -> None:
        """Adds a batch of images.

        Args:
            pred_depth: ``(B, 1, H, W)`` predicted depth, metres, at the ground truth's size.
            gt_depth: ``(B, 1, H, W)`` true depth, metres; 0 where not measured.
            mask: optional ``(B, 1, H, W)`` or ``(B, H, W)`` bool selection of pixels.

        Raises:
            ValueError: on shapes that do not match (see :func:`image_depth_metrics`).
        """
        batch = _as_batch(gt_depth, "gt_depth", "(B, 1, H, W)")
        if _as_batch(pred_depth, "pred_depth", "(B, 1, H, W)") != batch:
            raise ValueError(
                f"pred_depth: expected batch size {batch} (that of gt_depth), got {tuple(pred_depth.shape)}"
            )
        if mask is not None and _as_batch(mask, "mask", "(B, 1, H, W) or (B, H, W)") != batch:
            raise ValueError(f"mask: expected batch size {batch} (that of gt_depth), got {tuple(mask.shape)}")
        for index in range(batch):
            pred, gt = _valid_pixels(
                pred_depth[index],
                gt_depth[index],
                None if mask is None else mask[index],
                self.min_depth,
                self.max_depth,
                self.garg_crop,
            )
            if gt.size == 0:
                self._skipped += 1
                continue
            scaled, ratio = _metrics_of_valid(pred, gt, True, self.min_depth, self.max_depth)
            unscaled, _ = _metrics_of_valid(pred, gt, False, self.min_depth, self.max_depth)
            self._scaled.append(scaled)
            self._unscaled.append(unscaled)
            self._ratios.append(ratio)

    def result(self) -> dict:
        """The metrics averaged over the images added so far.

        Returns:
            ``{"median_scaled": {name: mean}, "unscaled": {name: mean}, "images": n,
            "images_skipped": k, "scale_ratio_median": m, "scale_ratio_std": s}`` where ``n`` is
            the number of images evaluated and ``k`` of those without a valid pixel. As
            Monodepth2 prints them, ``m`` is the median of the per-image median-scaling ratios
            and ``s = std(ratios / m)`` (relative spread, population std). With no image
            evaluated every metric, ``m`` and ``s`` are NaN and ``n`` is 0.
        """

        def mean_of(per_image: list[dict[str, float]]) -> dict[str, float]:
            if not per_image:
                return {name: math.nan for name in DEPTH_METRIC_NAMES}
            return {name: float(np.mean([metrics[name] for metrics in per_image])) for name in DEPTH_METRIC_NAMES}

        if self._ratios:
            ratios = np.asarray(self._ratios, dtype=np.float64)
            ratio_median = float(np.median(ratios))
            ratio_std = float(np.std(ratios / ratio_median))
        else:
            ratio_median = ratio_std = math.nan
        return {
            "median_scaled": mean_of(self._scaled),
            "unscaled": mean_of(self._unscaled),
            "images": len(self._scaled),
            "images_skipped": self._skipped,
            "scale_ratio_median": ratio_median,
            "scale_ratio_std": ratio_std,
        }
