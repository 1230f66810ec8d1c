"""Shared helpers of the geometry tests: the real trajectories and random test data."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

#: ../shared/data/trajectories beside the clone (see its README).
TRAJECTORIES = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "trajectories"

requires_trajectories = pytest.mark.skipif(
    not (TRAJECTORIES / "KITTI_00_gt.txt").is_file(),
    reason=f"the real trajectories are not at {TRAJECTORIES} (CI keeps them in ../shared beside the clone)",
)


@functools.lru_cache(maxsize=None)
def kitti_poses(name: str) -> np.ndarray:
    """(N, 4, 4) poses of KITTI_00_<name>.txt, read with numpy only (independent of the reader)."""
    rows = np.loadtxt(TRAJECTORIES / f"KITTI_00_{name}.txt")
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = rows.reshape(-1, 3, 4)
    poses.setflags(write=False)
    return poses


def random_rotations(rng: np.random.Generator, count: int) -> np.ndarray:
    """(count, 3, 3) uniformly random rotations (QR of Gaussian matrices, det fixed to +1)."""
    q, r = np.linalg.qr(rng.normal(size=(count, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1
    return q


def random_drive(rng: np.random.Generator, count: int, step_metres: float = 1.0) -> np.ndarray:
    """(count, 4, 4) camera-to-world poses of a smooth drive: forward steps, slow turns."""
    from asanet.geometry.reference import so3_exp_series

    yaw_rates = np.cumsum(rng.normal(scale=0.004, size=count))
    small = np.stack(
        [rng.normal(scale=0.002, size=count), 0.02 * np.sin(yaw_rates), rng.normal(scale=0.002, size=count)], 1
    )
    increments = so3_exp_series(small)
    poses = np.tile(np.eye(4), (count, 1, 1))
    for i in range(1, count):
        motion = np.eye(4)
        motion[:3, :3] = increments[i]
        motion[:3, 3] = [rng.normal(scale=0.02), rng.normal(scale=0.01), step_metres]
        poses[i] = poses[i - 1] @ motion
    return poses


def perturb(rng: np.random.Generator, poses: np.ndarray, rotation_noise: float, translation_noise: float) -> np.ndarray:
    """Accumulates noisy frame-to-frame motions of ``poses`` into a drifting estimate."""
    from asanet.geometry.reference import so3_exp_series

    motions = np.linalg.inv(poses[:-1]) @ poses[1:]
    noise = np.tile(np.eye(4), (len(motions), 1, 1))
    noise[:, :3, :3] = so3_exp_series(rng.normal(scale=rotation_noise, size=(len(motions), 3)))
    noise[:, :3, 3] = rng.normal(scale=translation_noise, size=(len(motions), 3))
    estimate = [poses[0]]
    for motion in motions @ noise:
        estimate.append(estimate[-1] @ motion)
    return np.stack(estimate)


def sim3(scale: float, rotation: np.ndarray, translation: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Poses moved by the world similarity X -> s R X + t, in numpy: [R R_i | s R t_i + t]."""
    moved = poses.copy()
    moved[:, :3, :3] = rotation @ poses[:, :3, :3]
    moved[:, :3, 3] = scale * poses[:, :3, 3] @ rotation.T + translation
    return moved
