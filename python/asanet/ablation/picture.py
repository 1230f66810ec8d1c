"""The ablation's learning curves as one picture, drawn with OpenCV: a panel per metric, a line
per row (the mean over seeds at each validation), the seeds' range shaded."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .._atomic import PathLike, write_png_atomic

#: Line colours (BGR), one per row in order, repeated after the last.
COLOURS = ((180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148), (75, 86, 140),
           (194, 119, 227), (127, 127, 127), (34, 189, 188), (207, 190, 23))

_PANEL_WIDTH, _PANEL_HEIGHT = 640, 440
_MARGIN_LEFT, _MARGIN_RIGHT, _MARGIN_TOP, _MARGIN_BOTTOM = 78, 24, 44, 58
_LEGEND_ROW_HEIGHT = 24
_LEGEND_COLUMNS = 5
_SHADE_OPACITY = 0.22


@dataclass(frozen=True)
class Curve:
    """One row's curve in one panel: ``steps (N,)``, ``mean``, ``low``, ``high`` (N,) over seeds."""

    steps: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray


def nice_ticks(low: float, high: float, count: int = 5) -> list[float]:
    """Round tick values (1, 2 or 5 times a power of ten apart) covering ``[low, high]``, about ``count`` of them."""
    if not high > low:
        high = low + (abs(low) or 1.0)
    raw = (high - low) / max(count, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(factor * power for factor in (1.0, 2.0, 5.0, 10.0) if factor * power >= raw)
    first = math.floor(low / step + 1e-9) * step
    ticks, value = [], first
    while value <= high + 1e-9 * step:
        if value >= low - 1e-9 * step:
            ticks.append(round(value, 12))
        value += step
    return ticks


def _tick_label(value: float, ticks: list[float]) -> str:
    step = ticks[1] - ticks[0] if len(ticks) > 1 else 1.0
    digits = max(0, -math.floor(math.log10(step) + 1e-9))
    return f"{value:.{digits}f}"


def _text(image, text: str, origin, scale: float = 0.5, colour=(0, 0, 0), anchor: str = "left") -> None:
    """Draws ``text`` with its baseline at ``origin``; ``anchor`` ``"centre"`` or ``"right"`` aligns it there."""
    (width, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x = origin[0] - (width // 2 if anchor == "centre" else width if anchor == "right" else 0)
    cv2.putText(image, text, (int(x), int(origin[1])), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def _axis_ranges(curves: list, lowest: float | None) -> tuple[tuple[float, float], tuple[float, float]]:
    steps = np.concatenate([curve.steps for curve in curves])
    values = np.concatenate([np.concatenate([curve.low, curve.high]) for curve in curves])
    y_low = float(values.min()) if lowest is None else min(lowest, float(values.min()))
    y_high = float(values.max())
    padding = 0.06 * (y_high - y_low) if y_high > y_low else max(abs(y_high) * 0.1, 0.01)
    y_low = y_low if lowest is not None and y_low == lowest else y_low - padding
    return (0.0, max(float(steps.max()), 1.0)), (y_low, y_high + padding)


def draw_panel(image, origin: tuple[int, int], title: str, y_label: str, curves: list, note: str = "",
               lowest: float | None = None) -> None:
    """One panel at ``origin`` (top left) of ``image``: axes, ticks, labels, a shaded band and line per curve.

    Args:
        curves: ``(colour, Curve)`` pairs; an empty list draws the axes frame and ``"no data"``.
        lowest: the y axis starts at most here (0 for a ratio such as an IoU); None: from the data.
    """
    left, top = origin[0] + _MARGIN_LEFT, origin[1] + _MARGIN_TOP
    right, bottom = origin[0] + _PANEL_WIDTH - _MARGIN_RIGHT, origin[1] + _PANEL_HEIGHT - _MARGIN_BOTTOM
    _text(image, title, ((left + right) // 2, origin[1] + 26), 0.6, anchor="centre")
    _text(image, "training step", ((left + right) // 2, bottom + 46), 0.5, anchor="centre")
    cv2.rectangle(image, (left, top), (right, bottom), (0, 0, 0), 1)
    if not curves:
        _text(image, "no data", ((left + right) // 2, (top + bottom) // 2), 0.6, (90, 90, 90), "centre")
        return
    (x_low, x_high), (y_low, y_high) = _axis_ranges([curve for _, curve in curves], lowest)

    def to_pixels(steps, values) -> np.ndarray:
        x = left + (np.asarray(steps, dtype=np.float64) - x_low) / (x_high - x_low) * (right - left)
        y = bottom - (np.asarray(values, dtype=np.float64) - y_low) / (y_high - y_low) * (bottom - top)
        return np.round(np.stack([x, y], axis=1)).astype(np.int32)

    x_ticks, y_ticks = nice_ticks(x_low, x_high), nice_ticks(y_low, y_high)
    for tick in x_ticks:
        x = int(to_pixels([tick], [y_low])[0, 0])
        cv2.line(image, (x, bottom), (x, bottom + 5), (0, 0, 0), 1)
        _text(image, _tick_label(tick, x_ticks), (x, bottom + 22), 0.45, anchor="centre")
    for tick in y_ticks:
        y = int(to_pixels([x_low], [tick])[0, 1])
        cv2.line(image, (left - 5, y), (left, y), (0, 0, 0), 1)
        cv2.line(image, (left + 1, y), (right - 1, y), (232, 232, 232), 1)
        _text(image, _tick_label(tick, y_ticks), (left - 9, y + 5), 0.45, anchor="right")
    _draw_vertical_label(image, y_label, (origin[0] + 16, (top + bottom) // 2))
    for colour, curve in curves:
        band = np.concatenate([to_pixels(curve.steps, curve.high), to_pixels(curve.steps, curve.low)[::-1]])
        shaded = image.copy()
        cv2.fillPoly(shaded, [band.reshape(-1, 1, 2)], colour, cv2.LINE_AA)
        cv2.addWeighted(shaded, _SHADE_OPACITY, image, 1.0 - _SHADE_OPACITY, 0.0, dst=image)
    for colour, curve in curves:
        line = to_pixels(curve.steps, curve.mean)
        cv2.polylines(image, [line.reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        for x, y in line:
            cv2.circle(image, (int(x), int(y)), 3, colour, -1, cv2.LINE_AA)
    if note:
        _text(image, note, (left + 8, top + 18), 0.42, (90, 90, 90))


def _draw_vertical_label(image, text: str, centre: tuple[int, int]) -> None:
    """``text`` read bottom to top, centred at ``centre``."""
    (width, height), baseline = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
    strip = np.full((height + baseline + 4, width + 4, 3), 255, dtype=np.uint8)
    cv2.putText(strip, text, (2, height + 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    rotated = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
    rows, columns = rotated.shape[:2]
    top = max(centre[1] - rows // 2, 0)
    left = max(centre[0] - columns // 2, 0)
    region = image[top:top + rows, left:left + columns]
    np.minimum(region, rotated[:region.shape[0], :region.shape[1]], out=region)


def draw_learning_curves(path: PathLike, panels: list[dict], labels: list[str], title: str = "") -> None:
    """Writes the panels side by side with one legend below them, as a PNG at ``path`` (atomically).

    Args:
        panels: each ``{"title", "y_label", "curves": [Curve or None per label], "lowest": float or
            None}``; a None curve (no value for that row) is left out and named in the panel's note.
        labels: the legend entry of each row (its colour is :data:`COLOURS` in order).
        title: drawn at the top left.
    """
    columns = max(len(panels), 1)
    legend_rows = math.ceil(len(labels) / _LEGEND_COLUMNS)
    height = 30 + _PANEL_HEIGHT + 16 + legend_rows * _LEGEND_ROW_HEIGHT + 12
    image = np.full((height, columns * _PANEL_WIDTH, 3), 255, dtype=np.uint8)
    if title:
        _text(image, title, (14, 22), 0.55)
    for index, panel in enumerate(panels):
        drawn = [(COLOURS[row % len(COLOURS)], curve) for row, curve in enumerate(panel["curves"]) if curve is not None]
        missing = [labels[row] for row, curve in enumerate(panel["curves"]) if curve is None]
        note = f"no values: {', '.join(missing)}" if missing and drawn else ""
        draw_panel(image, (index * _PANEL_WIDTH, 30), panel["title"], panel["y_label"], drawn, note,
                   panel.get("lowest"))
    _draw_legend(image, labels, 30 + _PANEL_HEIGHT + 16)
    write_png_atomic(path, image)


def _draw_legend(image, labels: list[str], top: int) -> None:
    column_width = (image.shape[1] - 40) // _LEGEND_COLUMNS
    for index, label in enumerate(labels):
        row, column = divmod(index, _LEGEND_COLUMNS)
        x, y = 40 + column * column_width, top + row * _LEGEND_ROW_HEIGHT + 12
        colour = COLOURS[index % len(COLOURS)]
        cv2.rectangle(image, (x, y - 8), (x + 30, y + 4), tuple(int(255 - _SHADE_OPACITY * (255 - c)) for c in colour),
                      -1)
        cv2.line(image, (x, y - 2), (x + 30, y - 2), colour, 2, cv2.LINE_AA)
        _text(image, label, (x + 40, y + 3), 0.5)
