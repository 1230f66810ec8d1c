"""Trajectory files (KITTI and TUM) and nearest-timestamp association.

- KITTI odometry (``poses/XX.txt``): one pose per line, 12 numbers, the row-major top 3x4 of the
  camera-to-world pose ``w_T_ci``; no timestamps (frame i is line i).
- TUM RGB-D: ``timestamp tx ty tz qx qy qz qw`` per line, seconds and metres, the camera-to-world
  pose with a unit quaternion in (x, y, z, w) order; lines starting with ``#`` are comments.

Empty lines are skipped in both. Errors name the file and the 1-based line number.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple, Optional, Union

import numpy as np

from .._atomic import PathLike, write_text_atomic
from .._native import load_geometry_library
from .._validation import read_text
from ._arrays import ArrayLike, poses_batch, to_float64

native = load_geometry_library()

#: Supported file formats and the numbers on each of their lines.
TRAJECTORY_FORMATS = {"kitti": 12, "tum": 8}

#: Largest ``max|R^T R - I|`` accepted in a KITTI file (they print 7 to 9 digits).
ROTATION_TOLERANCE = 1e-4


class Trajectory(NamedTuple):
    """Camera-to-world poses, with timestamps when the file has them."""

    poses: np.ndarray  # (N, 4, 4) float64 w_T_ci
    timestamps: Optional[np.ndarray] = None  # (N,) float64 seconds, or None (KITTI)


def _check_format(format: str) -> int:
    if format not in TRAJECTORY_FORMATS:
        raise ValueError(f"format must be one of {', '.join(map(repr, TRAJECTORY_FORMATS))}, got {format!r}")
    return TRAJECTORY_FORMATS[format]


def _parse_rows(path: Path, numbers_per_line: int, format: str) -> tuple[np.ndarray, list[int]]:
    rows: list[list[float]] = []
    line_numbers: list[int] = []
    for line_number, line in enumerate(read_text(path, "trajectory file").split("\n"), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = text.split()
        if len(fields) != numbers_per_line:
            raise ValueError(
                f"{path}:{line_number}: expected {numbers_per_line} numbers per line for the "
                f"{format} format, got {len(fields)}"
            )
        try:
            values = [float(field) for field in fields]
        except ValueError:
            bad = next(field for field in fields if not _is_number(field))
            raise ValueError(f"{path}:{line_number}: {bad!r} is not a number") from None
        if not all(np.isfinite(values)):
            raise ValueError(f"{path}:{line_number}: the line holds NaN or infinity")
        rows.append(values)
        line_numbers.append(line_number)
    if not rows:
        raise ValueError(f"{path}: the file holds no poses")
    return np.asarray(rows, dtype=np.float64), line_numbers


def _is_number(field: str) -> bool:
    try:
        float(field)
    except ValueError:
        return False
    return True


def read_trajectory(path: PathLike, format: str = "kitti") -> Trajectory:
    """Reads a KITTI or TUM trajectory file.

    Args:
        path: the file.
        format: ``"kitti"`` or ``"tum"``.

    Returns:
        :class:`Trajectory` with ``(N, 4, 4)`` float64 poses ``w_T_ci`` and, for TUM, ``(N,)``
        timestamps (quaternions are normalised).

    Raises:
        ValueError: a line with the wrong count of numbers, a field that is not a number, NaN,
            a rotation block that is not a rotation (KITTI), a zero quaternion or timestamps that
            are not increasing (TUM), or no poses; the message names the file and line.
        FileNotFoundError: the file does not exist.
    """
    numbers_per_line = _check_format(format)
    path = Path(path)
    rows, line_numbers = _parse_rows(path, numbers_per_line, format)
    poses = np.tile(np.eye(4), (rows.shape[0], 1, 1))
    if format == "kitti":
        poses[:, :3, :] = rows.reshape(-1, 3, 4)
        rotations = poses[:, :3, :3]
        deviation = np.abs(np.einsum("nji,njk->nik", rotations, rotations) - np.eye(3)).max(axis=(1, 2))
        bad = np.flatnonzero((deviation > ROTATION_TOLERANCE) | (np.linalg.det(rotations) <= 0))
        if bad.size:
            index = int(bad[0])
            raise ValueError(
                f"{path}:{line_numbers[index]}: the 3x3 block is not a rotation "
                f"(max|R^T R - I| = {deviation[index]:.3g}, det = {np.linalg.det(rotations[index]):.6g})"
            )
        return Trajectory(poses)
    timestamps = rows[:, 0].copy()
    norms = np.linalg.norm(rows[:, 4:8], axis=1)
    bad = np.flatnonzero(norms < 1e-6)
    if bad.size:
        raise ValueError(f"{path}:{line_numbers[int(bad[0])]}: the quaternion (qx, qy, qz, qw) is zero")
    decreasing = np.flatnonzero(np.diff(timestamps) <= 0)
    if decreasing.size:
        raise ValueError(
            f"{path}:{line_numbers[int(decreasing[0]) + 1]}: timestamps must increase "
            f"({timestamps[decreasing[0] + 1]!r} follows {timestamps[decreasing[0]]!r})"
        )
    poses[:, :3, :3] = native.quaternions_to_rotations(np.ascontiguousarray(rows[:, 4:8]))
    poses[:, :3, 3] = rows[:, 1:4]
    return Trajectory(poses, timestamps)


def write_trajectory(
    path: PathLike,
    poses: Union[Trajectory, ArrayLike],
    format: str = "kitti",
    timestamps: Optional[ArrayLike] = None,
) -> None:
    """Writes a KITTI or TUM trajectory file atomically (temporary file, then ``os.replace``).

    Numbers are written with the shortest representation that reads back to the same float64.

    Args:
        path: the file to write.
        poses: a :class:`Trajectory`, or ``(N, 4, 4)``/``(N, 3, 4)`` camera-to-world poses.
        format: ``"kitti"`` or ``"tum"`` (which needs timestamps, from ``poses`` or the argument).
        timestamps: ``(N,)`` seconds for TUM; overrides those of a :class:`Trajectory`.
    """
    _check_format(format)
    if isinstance(poses, Trajectory):
        timestamps = poses.timestamps if timestamps is None else timestamps
        poses = poses.poses
    pose_array, _ = poses_batch("poses", poses)
    if not np.isfinite(pose_array).all():
        raise ValueError("poses must be finite (no NaN or infinity)")
    if format == "kitti":
        lines = [" ".join(repr(float(value)) for value in pose[:3].reshape(-1)) for pose in pose_array]
    else:
        if timestamps is None:
            raise ValueError("the tum format needs timestamps: pass a Trajectory with timestamps or timestamps=")
        stamps = to_float64("timestamps", timestamps)
        if stamps.shape != (pose_array.shape[0],):
            raise ValueError(f"timestamps must have shape ({pose_array.shape[0]},) like poses, got {stamps.shape}")
        quaternions = native.rotations_to_quaternions(np.ascontiguousarray(pose_array[:, :3, :3]))
        lines = [
            " ".join(repr(float(value)) for value in (stamp, *pose[:3, 3], *quaternion))
            for stamp, pose, quaternion in zip(stamps, pose_array, quaternions)
        ]
    header = "# timestamp tx ty tz qx qy qz qw\n" if format == "tum" else ""
    write_text_atomic(path, header + "\n".join(lines) + "\n")


def detect_trajectory_format(path: PathLike) -> str:
    """``"kitti"`` or ``"tum"`` from the count of numbers on the first pose line of ``path``."""
    path = Path(path)
    for line_number, line in enumerate(read_text(path, "trajectory file").split("\n"), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        count = len(text.split())
        for format, numbers in TRAJECTORY_FORMATS.items():
            if count == numbers:
                return format
        raise ValueError(
            f"{path}:{line_number}: {count} numbers on the line; expected 12 (kitti) or 8 (tum)"
        )
    raise ValueError(f"{path}: the file holds no poses")


def associate_timestamps(
    reference: ArrayLike, query: ArrayLike, max_difference: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """Matches each query timestamp to the nearest reference timestamp.

    Pairs farther apart than ``max_difference`` seconds are dropped; when several queries pick
    the same reference stamp only the closest keeps it (matches are one-to-one).

    Args:
        reference: ``(M,)`` timestamps (seconds), e.g. the ground truth's.
        query: ``(K,)`` timestamps, e.g. the estimate's.
        max_difference: the largest accepted ``|reference - query|``, seconds.

    Returns:
        ``(reference_indices, query_indices)``, int64 arrays of equal length in query order.
    """
    reference_array = to_float64("reference", reference)
    query_array = to_float64("query", query)
    for name, array in (("reference", reference_array), ("query", query_array)):
        if array.ndim != 1 or array.size == 0:
            raise ValueError(f"{name} must be a non-empty (N,) array of timestamps, got shape {array.shape}")
        if not np.isfinite(array).all():
            raise ValueError(f"{name} timestamps must be finite")
    if not (np.isfinite(max_difference) and max_difference >= 0):
        raise ValueError(f"max_difference must be a non-negative number of seconds, got {max_difference}")
    order = np.argsort(reference_array, kind="stable")
    sorted_reference = reference_array[order]
    right = np.clip(np.searchsorted(sorted_reference, query_array), 0, sorted_reference.size - 1)
    left = np.clip(right - 1, 0, sorted_reference.size - 1)
    pick_left = np.abs(sorted_reference[left] - query_array) <= np.abs(sorted_reference[right] - query_array)
    nearest = np.where(pick_left, left, right)
    difference = np.abs(sorted_reference[nearest] - query_array)
    candidates = np.flatnonzero(difference <= max_difference)
    # One-to-one: for each reference stamp keep the closest query (ties: the earlier query).
    best: dict[int, int] = {}
    for query_index in candidates[np.argsort(difference[candidates], kind="stable")]:
        best.setdefault(int(nearest[query_index]), int(query_index))
    query_indices = np.array(sorted(best.values()), dtype=np.int64)
    reference_indices = order[nearest[query_indices]].astype(np.int64)
    return reference_indices, query_indices


def associate_trajectories(
    gt: Trajectory, est: Trajectory, max_difference: float = 0.01
) -> tuple[Trajectory, Trajectory]:
    """The poses of ``gt`` and ``est`` at matching timestamps (see :func:`associate_timestamps`).

    Args:
        gt: ground truth with timestamps (a TUM file).
        est: estimate with timestamps.
        max_difference: seconds.

    Returns:
        ``(gt, est)`` restricted to the matched pairs, in the estimate's order.

    Raises:
        ValueError: a trajectory has no timestamps, or no pair matches.
    """
    for name, trajectory in (("gt", gt), ("est", est)):
        if not isinstance(trajectory, Trajectory) or trajectory.timestamps is None:
            raise ValueError(f"{name} must be a Trajectory with timestamps (read from a TUM file) to be associated")
    gt_indices, est_indices = associate_timestamps(gt.timestamps, est.timestamps, max_difference)
    if gt_indices.size == 0:
        raise ValueError(f"no timestamps of gt and est are within {max_difference} s of each other")
    return (
        Trajectory(gt.poses[gt_indices], gt.timestamps[gt_indices]),
        Trajectory(est.poses[est_indices], est.timestamps[est_indices]),
    )
