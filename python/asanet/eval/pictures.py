"""Pictures of depth, masks and errors as uint8 RGB arrays, and labelled grids of them.

Depth is shown as Monodepth2 shows it: the disparity ``1 / depth`` in the magma colour map,
normalised by its 95th percentile (near is bright). Masks are white on black; photometric errors
use the inferno map over a shared range so that two of them compare. Everything here is numpy +
OpenCV; :func:`write_picture` writes one as a PNG, atomically.

Example:
    >>> import numpy as np
    >>> depth_picture(np.full((4, 6), 10.0)).shape
    (4, 6, 3)
"""

from __future__ import annotations

from typing import Optional, Sequence

import cv2
import numpy as np

#: Height of the caption strip above each tile of a grid, pixels.
CAPTION_HEIGHT = 16


def _as_map(values, name: str) -> np.ndarray:
    """``(H, W)`` float64 of a ``(H, W)``, ``(1, H, W)`` or ``(1, 1, H, W)`` array or tensor."""
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    array = np.asarray(values, dtype=np.float64)
    while array.ndim > 2 and array.shape[0] == 1:
        array = array[0]
    if array.ndim != 2:
        raise ValueError(f"{name}: expected a single (H, W) map, got shape {np.shape(values)}")
    return array


def _colour_map(normalised: np.ndarray, colour_map: int) -> np.ndarray:
    """``normalised`` in [0, 1] through an OpenCV colour map, as RGB uint8."""
    grey = np.round(np.clip(np.nan_to_num(normalised), 0.0, 1.0) * 255.0).astype(np.uint8)
    return cv2.cvtColor(cv2.applyColorMap(grey, colour_map), cv2.COLOR_BGR2RGB)


def depth_picture(depth, vmax: Optional[float] = None) -> np.ndarray:
    """Magma picture of ``1 / depth``; ``vmax`` (a disparity) fixes the top of the scale.

    Pixels without depth (``<= 0``, e.g. the sky of true depth maps) are black.
    """
    depth = _as_map(depth, "depth")
    valid = np.isfinite(depth) & (depth > 0)
    disparity = np.where(valid, 1.0 / np.where(valid, depth, 1.0), 0.0)
    if vmax is None:
        vmax = float(np.percentile(disparity[valid], 95)) if valid.any() else 1.0
    picture = _colour_map(disparity / max(vmax, 1e-12), cv2.COLORMAP_MAGMA)
    picture[~valid] = 0
    return picture


def mask_picture(mask) -> np.ndarray:
    """White where ``mask`` is nonzero, black elsewhere."""
    mask = _as_map(mask, "mask") > 0
    return np.repeat((mask * 255).astype(np.uint8)[..., None], 3, axis=2)


def error_picture(error, vmax: float) -> np.ndarray:
    """Inferno picture of a non-negative error map on ``[0, vmax]``."""
    return _colour_map(_as_map(error, "error") / max(float(vmax), 1e-12), cv2.COLORMAP_INFERNO)


def image_picture(image) -> np.ndarray:
    """An RGB image ``(3, H, W)`` in [0, 1] (tensor or array) or ``(H, W, 3)`` uint8, as ``(H, W, 3)`` uint8."""
    if hasattr(image, "detach"):
        image = image.detach().cpu().numpy()
    array = np.asarray(image)
    while array.ndim > 3 and array.shape[0] == 1:
        array = array[0]
    if array.ndim == 3 and array.shape[0] == 3 and array.shape[2] != 3:
        array = array.transpose(1, 2, 0)
    if array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"image: expected (3, H, W) or (H, W, 3), got shape {np.shape(image)}")
    if array.dtype != np.uint8:
        array = np.round(np.clip(array, 0.0, 1.0) * 255.0).astype(np.uint8)
    return array


def grid(rows: Sequence[Sequence[tuple[np.ndarray, str]]], scale: int = 1) -> np.ndarray:
    """Tiles ``(picture, caption)`` pairs row by row, each with its caption above it.

    Args:
        rows: rows of ``(H, W, 3)`` uint8 RGB pictures of one size, each with a caption.
        scale: enlarge every picture this many times (nearest neighbour) first.

    Returns:
        ``(rows * (H * scale + CAPTION_HEIGHT), columns * W * scale, 3)`` uint8 RGB, white where
        a row is shorter than the longest.
    """
    tiles = [[(np.kron(p, np.ones((scale, scale, 1), dtype=np.uint8)) if scale > 1 else p, c) for p, c in row]
             for row in rows]
    height, width = tiles[0][0][0].shape[:2]
    columns = max(len(row) for row in tiles)
    canvas = np.full((len(tiles) * (height + CAPTION_HEIGHT), columns * width, 3), 255, dtype=np.uint8)
    for r, row in enumerate(tiles):
        for c, (picture, caption) in enumerate(row):
            if picture.shape[:2] != (height, width):
                raise ValueError(f"grid: picture {caption!r} is {picture.shape[:2]}, expected {(height, width)}")
            top, left = r * (height + CAPTION_HEIGHT), c * width
            canvas[top + CAPTION_HEIGHT : top + CAPTION_HEIGHT + height, left : left + width] = picture
            cv2.putText(canvas, caption, (left + 3, top + CAPTION_HEIGHT - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (0, 0, 0), 1, cv2.LINE_AA)
    return canvas


def write_picture(path, picture: np.ndarray) -> None:
    """Writes an ``(H, W, 3)`` uint8 RGB picture as a PNG at ``path``, atomically."""
    from .._atomic import write_png_atomic

    write_png_atomic(path, cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))


__all__ = ["CAPTION_HEIGHT", "depth_picture", "error_picture", "grid", "image_picture", "mask_picture", "write_picture"]
