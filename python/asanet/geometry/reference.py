"""Float64 numpy definitions of the geometry core, written from docs/conventions.md and
docs/evaluation.md independently of the Eigen module: the readable definition of what
:mod:`asanet.geometry` computes (as :mod:`asanet.ops.reference` is for the operators).

The tests compare asanet.geometry against these; benchmarks/bench_geometry.py times them against
the native module. They are vectorised, so that the benchmark compares against a fair numpy
baseline, not Python loops.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

KITTI_LENGTHS = (100, 200, 300, 400, 500, 600, 700, 800)


def skew(vectors: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 3, 3) cross-product matrices."""
    x, y, z = vectors[:, 0], vectors[:, 1], vectors[:, 2]
    zero = np.zeros_like(x)
    return np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=1).reshape(-1, 3, 3)


def so3_exp_series(axis_angles: np.ndarray) -> np.ndarray:
    """exp([r]x) by scaling and squaring of the matrix exponential series (no Rodrigues)."""
    matrices = skew(np.asarray(axis_angles, dtype=np.float64))
    # Angles up to pi become <= pi / 8 after 3 halvings, where 25 terms are exact to rounding.
    largest = float(np.abs(axis_angles).max(initial=0.0)) * np.sqrt(3.0)
    squarings = max(0, int(np.ceil(np.log2(max(largest, 1e-300) / 0.4))))
    scaled = matrices / 2.0**squarings
    result = np.tile(np.eye(3), (len(matrices), 1, 1))
    term = result.copy()
    for k in range(1, 26):
        term = term @ scaled / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def quaternion_to_rotation(quaternions: np.ndarray) -> np.ndarray:
    """(N, 4) (qx, qy, qz, qw) -> (N, 3, 3), normalised first (the textbook formula)."""
    q = quaternions / np.linalg.norm(quaternions, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=1,
    ).reshape(-1, 3, 3)


def to_homogeneous(poses: np.ndarray) -> np.ndarray:
    """(N, 3, 4) or (N, 4, 4) -> (N, 4, 4)."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape[1] == 4:
        return poses.copy()
    result = np.tile(np.eye(4), (len(poses), 1, 1))
    result[:, :3, :] = poses
    return result


def umeyama(source: np.ndarray, target: np.ndarray, with_scale: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama (1991), eq. 34-42: minimises sum |target - (s R source + t)|^2; (N, 3) inputs."""
    source_mean, target_mean = source.mean(axis=0), target.mean(axis=0)
    source_centred, target_centred = source - source_mean, target - target_mean
    covariance = target_centred.T @ source_centred / len(source)
    u, singular_values, vt = np.linalg.svd(covariance)
    signs = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        signs[2] = -1.0
    rotation = u @ np.diag(signs) @ vt
    source_variance = (source_centred**2).sum() / len(source)
    scale = float((singular_values * signs).sum() / source_variance) if with_scale else 1.0
    translation = target_mean - scale * rotation @ source_mean
    return scale, rotation, translation


def scale_only(source: np.ndarray, target: np.ndarray) -> float:
    return float((source * target).sum() / (source**2).sum())


def align(gt: np.ndarray, est: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray, tuple]:
    """docs/evaluation.md: both relative to their first frame, est aligned on positions, applied to poses."""
    gt = to_homogeneous(gt)
    est = to_homogeneous(est)
    gt_relative = np.linalg.inv(gt[0]) @ gt
    est_relative = np.linalg.inv(est[0]) @ est
    gt_positions, est_positions = gt_relative[:, :3, 3], est_relative[:, :3, 3]
    if mode == "none":
        similarity = (1.0, np.eye(3), np.zeros(3))
    elif mode == "scale":
        similarity = (scale_only(est_positions, gt_positions), np.eye(3), np.zeros(3))
    else:
        similarity = umeyama(est_positions, gt_positions, with_scale=mode == "7dof")
    scale, rotation, translation = similarity
    aligned = est_relative.copy()
    aligned[:, :3, :3] = rotation @ est_relative[:, :3, :3]
    aligned[:, :3, 3] = scale * est_positions @ rotation.T + translation
    return gt_relative, aligned, similarity


def rotation_angles(matrices: np.ndarray) -> np.ndarray:
    """KITTI devkit rotationError: acos(clamp((trace - 1) / 2)), radians."""
    cosine = 0.5 * (np.trace(matrices[:, :3, :3], axis1=1, axis2=2) - 1.0)
    return np.arccos(np.clip(cosine, -1.0, 1.0))


def motion_errors(gt: np.ndarray, est: np.ndarray, first: np.ndarray, last: np.ndarray) -> np.ndarray:
    """E = inv(inv(P_f) P_l) inv(G_f) G_l for index arrays first, last."""
    gt_motion = np.linalg.inv(gt[first]) @ gt[last]
    est_motion = np.linalg.inv(est[first]) @ est[last]
    return np.linalg.inv(est_motion) @ gt_motion


def odometry_metrics(
    gt: np.ndarray, est: np.ndarray, mode: str = "7dof", lengths: Sequence[float] = KITTI_LENGTHS, step: int = 10
) -> dict:
    """docs/evaluation.md metrics: t_err %, r_err deg/100 m, ATE m, RPE m and deg, per length."""
    gt_relative, est_aligned, similarity = align(gt, est, mode)
    count = len(gt_relative)
    steps = np.linalg.norm(np.diff(gt_relative[:, :3, 3], axis=0), axis=1)
    distances = np.concatenate([[0.0], np.cumsum(steps)])
    firsts, lasts, segment_lengths = [], [], []
    starts = np.arange(0, count, step)
    for length in lengths:
        # The devkit's last frame: the first i >= first with distances[i] > distances[first] + length.
        last = np.searchsorted(distances, distances[starts] + length, side="right")
        keep = last < count
        firsts.append(starts[keep])
        lasts.append(last[keep])
        segment_lengths.append(np.full(keep.sum(), float(length)))
    first = np.concatenate(firsts)
    last = np.concatenate(lasts)
    segment_length = np.concatenate(segment_lengths)
    errors = motion_errors(gt_relative, est_aligned, first, last)
    translation = np.linalg.norm(errors[:, :3, 3], axis=1) / segment_length
    rotation = rotation_angles(errors) / segment_length
    per_length = {}
    for length in lengths:
        selected = segment_length == float(length)
        if selected.any():
            per_length[length] = {
                "t_err": 100.0 * translation[selected].mean(),
                "r_err": math.degrees(1.0) * 100.0 * rotation[selected].mean(),
                "segments": int(selected.sum()),
            }
    ate = math.sqrt(((gt_relative[:, :3, 3] - est_aligned[:, :3, 3]) ** 2).sum(axis=1).mean())
    consecutive = np.arange(count - 1)
    frame_errors = motion_errors(gt_relative, est_aligned, consecutive, consecutive + 1)
    return {
        "t_err": 100.0 * translation.mean() if len(first) else math.nan,
        "r_err": math.degrees(1.0) * 100.0 * rotation.mean() if len(first) else math.nan,
        "ate": ate,
        "rpe_trans": float(np.linalg.norm(frame_errors[:, :3, 3], axis=1).mean()),
        "rpe_rot": math.degrees(float(rotation_angles(frame_errors).mean())),
        "scale": similarity[0],
        "segments": int(len(first)),
        "per_length": per_length,
    }
