"""Umeyama alignment of point sets and trajectories (SE(3), Sim(3) and scale-only).

Built on ``Eigen::umeyama``; the degenerate cases it does not reject (fewer than 3 points,
coincident or collinear points, NaN) raise ``ValueError`` here.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._native import load_geometry_library
from .._validation import check_shape
from ._arrays import ArrayLike, poses_batch, result_like, to_float64

native = load_geometry_library()

#: Alignment choices of :func:`align_trajectories` and :func:`~asanet.geometry.odometry_metrics`.
ALIGNMENTS = ("none", "scale", "6dof", "7dof")


class Similarity(NamedTuple):
    """A similarity ``X -> scale * rotation @ X + translation``."""

    scale: float
    rotation: np.ndarray  # (3, 3)
    translation: np.ndarray  # (3,)


class AlignedTrajectories(NamedTuple):
    """Both trajectories relative to their first frame, the estimate aligned to the ground truth."""

    gt: np.ndarray  # (N, 4, 4) c0_T_ci of the ground truth
    est: np.ndarray  # (N, 4, 4) the estimate, re-expressed then moved by `alignment`
    alignment: Similarity


def _point_sets(source: ArrayLike, target: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    source_array = to_float64("source", source)
    target_array = to_float64("target", target)
    check_shape("source", source_array, [(None, 3)], "(N points x, y, z)")
    check_shape("target", target_array, [(None, 3)], "(N points x, y, z)")
    if source_array.shape[0] != target_array.shape[0]:
        raise ValueError(
            f"source and target must have the same number of points, got {source_array.shape[0]} "
            f"and {target_array.shape[0]}"
        )
    return source_array, target_array


def umeyama(source: ArrayLike, target: ArrayLike, with_scale: bool = True) -> Similarity:
    """Least-squares similarity (Umeyama 1991) mapping ``source`` onto ``target``.

    Minimises ``sum_i |target_i - (scale R source_i + t)|^2`` over rotations ``R``, translations
    ``t`` and, with ``with_scale``, ``scale > 0`` (Sim(3), 7-DoF; else SE(3), 6-DoF, scale 1).

    Args:
        source: ``(N, 3)`` points, ``N >= 3``, not coincident and not collinear.
        target: ``(N, 3)`` corresponding points, likewise.
        with_scale: estimate the scale (7-DoF) or fix it to 1 (6-DoF).

    Returns:
        :class:`Similarity` ``(scale, R (3, 3), t (3,))`` as float64 numpy values.

    Raises:
        ValueError: fewer than 3 points, different counts, NaN/inf, coincident or collinear
            points (the rotation is then not unique).

    Example:
        >>> source = np.random.default_rng(0).normal(size=(10, 3))
        >>> scale, R, t = umeyama(source, 2.0 * source + 1.0)
        >>> round(scale, 12), np.allclose(R, np.eye(3)), np.allclose(t, 1.0)
        (2.0, True, True)
    """
    source_array, target_array = _point_sets(source, target)
    scale, rotation, translation = native.umeyama(source_array, target_array, "7dof" if with_scale else "6dof")
    return Similarity(float(scale), rotation, translation)


def align_scale(source: ArrayLike, target: ArrayLike) -> float:
    """Scale-only alignment: ``s = sum_i target_i . source_i / sum_i |source_i|^2``.

    The least-squares ``s`` of ``target ~ s source`` with no rotation or translation, for point
    sets that share an origin (trajectories re-expressed relative to their first frame; the
    snippet scaling of Monodepth2 and SC-SfMLearner).

    Args:
        source: ``(N, 3)``, ``N >= 3``, not all at the origin.
        target: ``(N, 3)``.

    Returns:
        The scale ``s``.
    """
    source_array, target_array = _point_sets(source, target)
    return float(native.umeyama(source_array, target_array, "scale")[0])


def apply_sim3(w_T_c: ArrayLike, scale: float, rotation: ArrayLike, translation: ArrayLike) -> np.ndarray:
    """Moves camera poses by the similarity ``X -> scale R X + t`` of the world.

    Camera centres ``t_i`` go to ``scale R t_i + t`` and orientations ``R_i`` to ``R R_i``, so the
    poses stay rigid: ``[R R_i | scale R t_i + t]``.

    Args:
        w_T_c: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses.
        scale: ``> 0``.
        rotation: ``(3, 3)`` rotation.
        translation: ``(3,)``.

    Returns:
        ``(N, 4, 4)`` moved poses (a torch tensor if ``w_T_c`` is one).
    """
    poses, _ = poses_batch("w_T_c", w_T_c)
    rotation_array = to_float64("rotation", rotation)
    translation_array = to_float64("translation", translation)
    check_shape("rotation", rotation_array, [(3, 3)], "(rotation matrix)")
    check_shape("translation", translation_array, [(3,)], "(translation vector)")
    return result_like(w_T_c)(native.apply_similarity(poses, float(scale), rotation_array, translation_array))


def check_alignment(align: str) -> str:
    if align not in ALIGNMENTS:
        raise ValueError(f"align must be one of {', '.join(map(repr, ALIGNMENTS))}, got {align!r}")
    return align


def trajectory_pair(gt: ArrayLike, est: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Converts and checks a ground-truth/estimate pair of ``(N, 4, 4)``/``(N, 3, 4)`` poses."""
    gt_array = to_float64("gt", gt)
    est_array = to_float64("est", est)
    check_shape("gt", gt_array, [(None, 4, 4), (None, 3, 4)], "(camera-to-world poses)")
    check_shape("est", est_array, [(None, 4, 4), (None, 3, 4)], "(camera-to-world poses)")
    if gt_array.shape[0] != est_array.shape[0]:
        raise ValueError(
            f"gt and est must have the same number of poses, got {gt_array.shape[0]} and {est_array.shape[0]}"
            " (associate TUM trajectories by timestamp first)"
        )
    return gt_array, est_array


def align_trajectories(gt: ArrayLike, est: ArrayLike, align: str = "7dof") -> AlignedTrajectories:
    """Re-expresses both trajectories relative to their first frame and aligns the estimate
    (docs/evaluation.md, visual odometry).

    ``c0_T_ci = inv(w_T_c0) w_T_ci`` for each; then the similarity from the estimated positions to
    the ground-truth positions (``"7dof"`` Sim(3), ``"6dof"`` SE(3), ``"scale"`` scale only,
    ``"none"`` identity) is applied to the estimated poses with :func:`apply_sim3`.

    Args:
        gt: ``(N, 4, 4)`` or ``(N, 3, 4)`` ground-truth camera-to-world poses, ``N >= 3``.
        est: the same for the estimate, same ``N``.
        align: one of :data:`ALIGNMENTS`.

    Returns:
        :class:`AlignedTrajectories` ``(gt, est, alignment)`` as numpy float64.
    """
    check_alignment(align)
    gt_array, est_array = trajectory_pair(gt, est)
    gt_relative, est_aligned, (scale, rotation, translation) = native.align_trajectories(gt_array, est_array, align)
    return AlignedTrajectories(gt_relative, est_aligned, Similarity(float(scale), rotation, translation))
