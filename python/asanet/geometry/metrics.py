"""Visual-odometry metrics (docs/evaluation.md, visual odometry): KITTI segment errors, ATE and RPE."""

from __future__ import annotations

import math
from typing import Any, Sequence

from .._native import load_geometry_library
from ._arrays import ArrayLike
from .alignment import check_alignment, trajectory_pair

native = load_geometry_library()

#: Segment lengths of the KITTI odometry devkit, metres.
KITTI_SEGMENT_LENGTHS = (100, 200, 300, 400, 500, 600, 700, 800)
#: The devkit starts a segment every 10 frames.
KITTI_SEGMENT_STEP = 10

_PERCENT = 100.0
_DEGREES_PER_100M = 180.0 / math.pi * 100.0


def odometry_metrics(
    gt: ArrayLike,
    est: ArrayLike,
    align: str = "7dof",
    lengths: Sequence[float] = KITTI_SEGMENT_LENGTHS,
    step: int = KITTI_SEGMENT_STEP,
) -> dict[str, Any]:
    """Odometry errors of ``est`` against ``gt`` (docs/evaluation.md, visual odometry; paper Table 2).

    Both trajectories are re-expressed relative to their first frame and the estimate is aligned
    to the ground truth on positions (``align``: ``"7dof"`` Umeyama Sim(3), ``"6dof"`` SE(3),
    ``"scale"`` scale only, ``"none"``); the alignment is applied to the estimated poses. Then:

    - KITTI devkit segment errors: a segment starts every ``step`` frames; for each length ``L``
      its last frame is the first one whose travelled ground-truth distance exceeds the first
      frame's plus ``L`` (segments running past the end are skipped);
      ``E = inv(inv(P_f) P_l) inv(G_f) G_l``, ``t = |t_E| / L``,
      ``r = acos(clamp((trace(R_E) - 1) / 2, -1, 1)) / L``; averaged over all segments of the
      sequence (the devkit's average, not a mean of per-length means).
    - ATE: RMSE of the aligned positions, ``sqrt(mean_i |p_gt,i - p_est,i|^2)``.
    - RPE: the same ``E`` for consecutive frames, mean ``|t_E|`` and mean rotation angle.

    Re-expression is rigid, so with ``align="none"`` the segment errors and RPE are the devkit's
    numbers on the raw files.

    Args:
        gt: ``(N, 4, 4)`` or ``(N, 3, 4)`` ground-truth camera-to-world poses ``w_T_ci`` (metres).
        est: the estimated poses for the same frames (``N`` equal, ``N >= 3``).
        align: ``"none"``, ``"scale"``, ``"6dof"`` or ``"7dof"``.
        lengths: segment lengths in metres (the KITTI ones by default).
        step: frames between segment starts.

    Returns:
        A dict of floats: ``t_err`` (%), ``r_err`` (deg / 100 m), ``ate`` (m), ``rpe_trans`` (m),
        ``rpe_rot`` (deg), ``scale`` (the alignment's, 1 for none/6dof), ``segments`` (count),
        ``frames`` (N), ``align``, and ``per_length``: ``{length: {"t_err", "r_err", "segments"}}``
        for the lengths with at least one segment. ``t_err``/``r_err`` are NaN when no segment
        fits (a trajectory shorter than the shortest length).

    Raises:
        ValueError: mismatched lengths, fewer than 3 poses, NaN/inf, rotation blocks that are not
            rotations, degenerate positions for the chosen alignment, bad ``lengths``/``step``.
    """
    check_alignment(align)
    gt_array, est_array = trajectory_pair(gt, est)
    if isinstance(step, bool) or not isinstance(step, int):
        raise TypeError(f"step must be an int (frames), got {type(step).__name__}")
    raw = native.odometry_metrics(gt_array, est_array, align, [float(length) for length in lengths], step)
    return {
        "t_err": raw["translation_error"] * _PERCENT,
        "r_err": raw["rotation_error"] * _DEGREES_PER_100M,
        "ate": raw["ate"],
        "rpe_trans": raw["rpe_translation"],
        "rpe_rot": math.degrees(raw["rpe_rotation"]),
        "scale": float(raw["alignment"][0]),
        "segments": raw["segments"],
        "frames": int(gt_array.shape[0]),
        "align": align,
        "per_length": _per_length(raw["per_length"], lengths),
    }


def _per_length(entries: list, lengths: Sequence[float]) -> dict:
    """The native module's per-length errors in the units of :func:`odometry_metrics`, keyed by
    the lengths as the caller gave them."""
    keys = {float(length): length for length in lengths}
    return {
        keys[entry["length"]]: {
            "t_err": entry["translation_error"] * _PERCENT,
            "r_err": entry["rotation_error"] * _DEGREES_PER_100M,
            "segments": entry["segments"],
        }
        for entry in entries
    }
