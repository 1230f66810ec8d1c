"""Depth evaluation of a model on KITTI raw with exported ground truth: the Eigen protocol
(docs/evaluation.md, depth).

For every line of the split (``<date>/<drive> <frame> l|r``) the image is read from the KITTI
raw folder and resized to the network size, the predicted disparity is resized to the ground
truth's size and inverted, and the image's metrics are computed on the Garg crop with
``1e-3 < gt < 80``, median-scaled and unscaled, then averaged over images
(:class:`~asanet.metrics.DepthMetricAccumulator`). The ground truth is the ``.npz`` of
``asanet export-gt-depth`` (by default ``gt_depths.npz`` beside the split file, where
Monodepth2's ``export_gt_depth.py`` puts it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import torch
import torch.nn.functional as F

from .._atomic import PathLike
from ..data.ground_truth import GROUND_TRUTH_NAME, ground_truth_for_split
from ..data.images import load_resized
from ..data.kitti_raw import detect_extension, raw_image_path, read_split
from ..data.snippets import to_tensor_image
from ..metrics import DepthMetricAccumulator
from .model import InferenceModel, ProgressCallback

#: Valid ground truth and clamp range of the Eigen protocol, metres.
EIGEN_MIN_DEPTH, EIGEN_MAX_DEPTH = 1e-3, 80.0


def evaluate_kitti_depth(
    model: InferenceModel,
    data_root: PathLike,
    split: PathLike,
    gt_depth: Optional[PathLike] = None,
    progress: Optional[ProgressCallback] = None,
    batch_size: int = 8,
) -> dict:
    """The Eigen-protocol depth metrics of ``model`` on the images of a KITTI raw split.

    Args:
        model: the networks (:func:`~asanet.eval.load_model`).
        data_root: the KITTI raw folder (Monodepth2 layout).
        split: the split file (e.g. Monodepth2's ``splits/eigen/test_files.txt``).
        gt_depth: the exported ground truth; default ``gt_depths.npz`` beside ``split``.
        progress: called with ``(images done, total)``.
        batch_size: images per network call.

    Returns:
        :meth:`DepthMetricAccumulator.result` (``median_scaled`` and ``unscaled`` metrics keyed
        ``abs_rel``, ``sq_rel``, ``rmse``, ``rmse_log``, ``a1``, ``a2``, ``a3``, the images and
        the median and relative spread of the scale ratios), plus ``split`` and ``gt_depth``.

    Raises:
        FileNotFoundError: a missing folder, split, ground-truth file or image (named).
        ValueError: a malformed split, or ground truth exported from another split.
    """
    root, split = Path(data_root), Path(split)
    if not root.is_dir():
        raise FileNotFoundError(f"KITTI raw folder not found: {root}")
    entries = read_split(split, root)
    if not entries:
        raise ValueError(f"split file {split} lists no images")
    gt_path = Path(gt_depth) if gt_depth is not None else split.parent / GROUND_TRUTH_NAME
    if not gt_path.is_file():
        raise FileNotFoundError(
            f"ground-truth depth not found: {gt_path} (write it with `asanet export-gt-depth --data-path {root} "
            f"--split-file {split} --out {gt_path}`)"
        )
    ground_truth = ground_truth_for_split(gt_path, entries, str(split))
    accumulator = DepthMetricAccumulator(EIGEN_MIN_DEPTH, EIGEN_MAX_DEPTH, garg_crop=True)
    extensions: dict = {}
    for start in range(0, len(entries), batch_size):
        images = [_network_image(root, entry, extensions, model.size) for entry in entries[start : start + batch_size]]
        with torch.inference_mode():
            disparity = 1.0 / model.depth(torch.stack(images))  # the scaled disparity at the network size
        for offset, gt in enumerate(ground_truth[start : start + batch_size]):
            resized = F.interpolate(disparity[offset : offset + 1], size=gt.shape, mode="bilinear", align_corners=False)
            accumulator.add((1.0 / resized).cpu().numpy(), gt[None, None])
        if progress is not None:
            progress(min(start + batch_size, len(entries)), len(entries))
    return {**accumulator.result(), "split": str(split), "gt_depth": str(gt_path)}


def _network_image(root: Path, entry, extensions: dict, size) -> torch.Tensor:
    """The ``(3, H, W)`` image of a split entry at the network ``size`` (``extensions`` caches each
    drive's image file extension)."""
    key = (entry.folder, entry.camera)
    if key not in extensions:
        extensions[key] = detect_extension(root, entry)
    path = raw_image_path(root, entry.folder, entry.camera, entry.frame, extensions[key])
    if not path.is_file():
        raise FileNotFoundError(f"image of split line '{entry.folder} {entry.frame}' not found: {path}")
    return to_tensor_image(load_resized(path, size)[0])


__all__ = ["EIGEN_MAX_DEPTH", "EIGEN_MIN_DEPTH", "GROUND_TRUTH_NAME", "evaluate_kitti_depth"]
