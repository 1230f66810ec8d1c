"""Top-view drawing of aligned trajectories with OpenCV."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .._atomic import PathLike, write_png_atomic

_AXIS_NAMES = ("x", "y", "z")
#: Line colours (BGR) of the trajectories, in order: dark grey for the first (the ground truth).
_COLOURS = ((60, 60, 60), (40, 90, 230), (200, 120, 30), (60, 170, 60))
#: How many trajectories one picture shows.
MAX_CURVES = len(_COLOURS)


def top_view_axes(positions: np.ndarray) -> tuple[int, int]:
    """The two world axes with the largest extent of ``positions`` ``(N, 3)``, in axis order.

    For KITTI camera-to-world poses (y down) this is ``(x, z)``, the bird's-eye view.
    """
    extent = positions.max(axis=0) - positions.min(axis=0)
    first, second = sorted(np.argsort(extent)[-2:].tolist())
    return first, second


def draw_top_view(
    path: PathLike,
    positions: Sequence[np.ndarray],
    labels: Sequence[str] = ("ground truth", "estimate"),
    title: str = "",
    size: int = 800,
) -> None:
    """Draws trajectories seen from above into a PNG at ``path`` (written atomically).

    The first trajectory (the ground truth, when there is one) chooses the two axes shown and is
    marked at its start; the others should be aligned to it.

    Args:
        path: output image (``.png``).
        positions: one ``(N_k, 3)`` array of camera centres (metres) per trajectory, at most
            :data:`MAX_CURVES`, each with ``N_k >= 2``.
        labels: a legend entry per trajectory.
        title: text drawn at the top left (e.g. the metrics).
        size: image width and height, pixels.
    """
    import cv2  # only the plot needs OpenCV

    curves = _checked_curves(positions, labels)
    horizontal, vertical = top_view_axes(curves[0])
    both = np.concatenate(curves)[:, [horizontal, vertical]]
    low, high = both.min(axis=0), both.max(axis=0)
    margin = 60
    metres_to_pixels = (size - 2 * margin) / max(float((high - low).max()), 1e-9)
    centre = 0.5 * (low + high)

    def to_pixels(positions: np.ndarray) -> np.ndarray:
        planar = (positions[:, [horizontal, vertical]] - centre) * metres_to_pixels
        # Image rows grow downwards; the vertical world axis is drawn growing upwards.
        pixels = np.stack([size / 2 + planar[:, 0], size / 2 - planar[:, 1]], axis=1)
        return np.round(pixels).astype(np.int32).reshape(-1, 1, 2)

    image = np.full((size, size, 3), 255, dtype=np.uint8)
    for curve, colour in zip(curves, _COLOURS):
        cv2.polylines(image, [to_pixels(curve)], isClosed=False, color=colour, thickness=2, lineType=cv2.LINE_AA)
    start = to_pixels(curves[0][:1])[0, 0]
    cv2.circle(image, (int(start[0]), int(start[1])), 6, (0, 160, 0), thickness=-1, lineType=cv2.LINE_AA)
    axes = f"{_AXIS_NAMES[horizontal]} right, {_AXIS_NAMES[vertical]} up (m)"
    _draw_captions(image, labels, [axes, title] if title else [axes])
    _draw_scale_bar(image, (size - 2 * margin) / metres_to_pixels / 4, metres_to_pixels)
    write_png_atomic(path, image)


def _checked_curves(positions: Sequence[np.ndarray], labels: Sequence[str]) -> list[np.ndarray]:
    """The trajectories of :func:`draw_top_view` as float64 arrays, checked against its rules."""
    if isinstance(positions, np.ndarray):
        raise TypeError("positions must be a sequence of (N, 3) arrays, one per trajectory, not one array")
    curves = [np.asarray(curve, dtype=np.float64) for curve in positions]
    if not 1 <= len(curves) <= MAX_CURVES:
        raise ValueError(f"positions must hold 1 to {MAX_CURVES} trajectories, got {len(curves)}")
    if len(labels) != len(curves):
        raise ValueError(f"labels must have one entry per trajectory ({len(curves)}), got {len(labels)}")
    for index, curve in enumerate(curves):
        if curve.ndim != 2 or curve.shape[1] != 3 or curve.shape[0] < 2:
            raise ValueError(f"positions[{index}] must have shape (N, 3) with N >= 2, got {curve.shape}")
        if not np.isfinite(curve).all():
            raise ValueError(f"positions[{index}] must be finite")
    return curves


def _draw_captions(image: np.ndarray, labels: Sequence[str], lines: Sequence[str]) -> None:
    """The legend (a line of each trajectory's colour and its label) at the bottom left, and
    ``lines`` of text (the axes, the title) at the top left."""
    import cv2

    size = image.shape[0]
    font = cv2.FONT_HERSHEY_SIMPLEX
    for row, (label, colour) in enumerate(zip(labels, _COLOURS)):
        y = size - 23 - 22 * (len(labels) - 1 - row)
        cv2.line(image, (20, y - 5), (50, y - 5), colour, 2, cv2.LINE_AA)
        cv2.putText(image, label, (58, y), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for row, text in enumerate(lines):
        cv2.putText(image, text, (20, 24 + 22 * row), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)


def _draw_scale_bar(image: np.ndarray, about_metres: float, metres_to_pixels: float) -> None:
    """A bar of a round length near ``about_metres`` at the bottom right, with its length."""
    import cv2

    size = image.shape[0]
    bar_metres = _round_length(about_metres)
    bar_pixels = int(round(bar_metres * metres_to_pixels))
    cv2.line(image, (size - 30 - bar_pixels, size - 30), (size - 30, size - 30), (0, 0, 0), 2)
    cv2.putText(image, f"{bar_metres:g} m", (size - 30 - bar_pixels, size - 40), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (0, 0, 0), 1, cv2.LINE_AA)


def _round_length(length: float) -> float:
    """The largest of 1, 2, 5 times a power of ten not above ``length``."""
    power = 10.0 ** np.floor(np.log10(length))
    for factor in (5.0, 2.0, 1.0):
        if factor * power <= length:
            return float(factor * power)
    return float(power)
