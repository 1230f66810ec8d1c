"""KITTI calibration files and user-given intrinsics.

Formats read:
- KITTI raw ``calib_cam_to_cam.txt`` (``P_rect_02``, ``R_rect_00``, ``S_rect_02`` ...) and
  ``calib_velo_to_cam.txt`` (``R``, ``T``);
- KITTI odometry ``calib.txt`` (``P0:`` ... ``P3:``, 3x4 row-major projection matrices);
- a user intrinsics file: ``fx fy cx cy`` (4 numbers), a 3x3 ``K`` (9) or a 3x4 ``P`` (12), or a
  KITTI-style file with one of the keys ``K``, ``P2``, ``P_rect_02``.

Every error names the file and what was expected in it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .._atomic import PathLike
from .._validation import read_text


def read_calibration_file(path: PathLike) -> dict[str, np.ndarray]:
    """Parses ``key: numbers`` lines into float64 arrays; non-numeric values (dates) are skipped."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file not found: {path}")
    values: dict[str, np.ndarray] = {}
    for line in read_text(path, "calibration file").splitlines():
        key, separator, rest = line.partition(":")
        if not separator:
            continue
        try:
            values[key.strip()] = np.array([float(token) for token in rest.split()], dtype=np.float64)
        except ValueError:
            continue  # e.g. "calib_time: 09-Jan-2012 13:57:47"
    return values


def require_entry(calibration: dict[str, np.ndarray], key: str, count: int, path: PathLike) -> np.ndarray:
    """The entry ``key`` with exactly ``count`` numbers, or a ValueError naming the file."""
    if key not in calibration:
        raise ValueError(f"{path}: no '{key}:' entry (expected a line '{key}: ' followed by {count} numbers)")
    entry = calibration[key]
    if entry.size != count:
        raise ValueError(f"{path}: '{key}:' must have {count} numbers, got {entry.size}")
    return entry


def odometry_projection(calib_path: PathLike, camera: int = 2) -> np.ndarray:
    """``(3, 4)`` projection ``P{camera}`` of a KITTI odometry ``calib.txt``."""
    if camera not in (0, 1, 2, 3):
        raise ValueError(f"camera must be 0, 1, 2 or 3, got {camera}")
    calibration = read_calibration_file(calib_path)
    return require_entry(calibration, f"P{camera}", 12, calib_path).reshape(3, 4)


def raw_projection(cam_to_cam_path: PathLike, camera: int = 2) -> np.ndarray:
    """``(3, 4)`` rectified projection ``P_rect_0{camera}`` of a KITTI raw ``calib_cam_to_cam.txt``."""
    if camera not in (2, 3):
        raise ValueError(f"camera must be 2 (image_02) or 3 (image_03), got {camera}")
    calibration = read_calibration_file(cam_to_cam_path)
    return require_entry(calibration, f"P_rect_0{camera}", 12, cam_to_cam_path).reshape(3, 4)


def velodyne_to_image(calib_folder: PathLike, camera: int = 2) -> tuple[np.ndarray, tuple[int, int]]:
    """Projection from Velodyne points to rectified camera ``camera``, and that image's size.

    Follows Monodepth2's ``generate_depth_map``: ``P_rect_0c @ R_rect_00 @ [R | T]_velo_to_cam``.

    Returns:
        ``(3, 4)`` float64 matrix mapping homogeneous Velodyne points to homogeneous pixels, and
        the rectified image size ``(width, height)`` from ``S_rect_0c`` (the data package's
        size order; ``project_velodyne`` takes the ``(height, width)`` shape of its output).
    """
    folder = Path(calib_folder)
    cam_path, velo_path = folder / "calib_cam_to_cam.txt", folder / "calib_velo_to_cam.txt"
    cam_to_cam = read_calibration_file(cam_path)
    velo_to_cam = read_calibration_file(velo_path)
    rotation = require_entry(velo_to_cam, "R", 9, velo_path).reshape(3, 3)
    translation = require_entry(velo_to_cam, "T", 3, velo_path)
    cam_T_velo = np.eye(4)
    cam_T_velo[:3, :3], cam_T_velo[:3, 3] = rotation, translation
    rectify = np.eye(4)
    rectify[:3, :3] = require_entry(cam_to_cam, "R_rect_00", 9, cam_path).reshape(3, 3)
    projection = require_entry(cam_to_cam, f"P_rect_0{camera}", 12, cam_path).reshape(3, 4)
    width, height = require_entry(cam_to_cam, f"S_rect_0{camera}", 2, cam_path)
    return projection @ rectify @ cam_T_velo, (int(round(width)), int(round(height)))


def intrinsics_from_values(values: Sequence[float], source: str = "intrinsics") -> np.ndarray:
    """``(3, 3)`` K from ``fx fy cx cy`` (4), a row-major K (9) or a projection P (12 numbers)."""
    array = np.asarray(values, dtype=np.float64).ravel()
    if array.size == 4:
        fx, fy, cx, cy = array
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    elif array.size in (9, 12):
        K = array.reshape(3, -1)[:, :3].copy()
    else:
        raise ValueError(
            f"{source}: expected 4 numbers (fx fy cx cy), 9 (K) or 12 (P), got {array.size}"
        )
    if not (np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1])):
        raise ValueError(f"{source}: not a valid intrinsic matrix (positive fx, fy, last row 0 0 1): {K.tolist()}")
    return K


def read_intrinsics_file(path: PathLike) -> np.ndarray:
    """``(3, 3)`` K from a user intrinsics file (see the module docstring for the formats)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"intrinsics file not found: {path}")
    calibration = read_calibration_file(path)
    for key in ("K", "P2", "P_rect_02"):
        if key in calibration:
            return intrinsics_from_values(calibration[key], f"{path} ('{key}:')")
    try:
        numbers = [float(token) for token in read_text(path, "intrinsics file").split()]
    except ValueError:
        raise ValueError(
            f"{path}: expected 'fx fy cx cy', a 3x3 K, a 3x4 P, or a line 'K:', 'P2:' or 'P_rect_02:'"
        ) from None
    return intrinsics_from_values(numbers, str(path))


def format_calibration_line(key: str, matrix: np.ndarray) -> str:
    """One ``key: v1 v2 ...`` line, row-major, in KITTI's exponent notation."""
    return f"{key}: " + " ".join(f"{value:.12e}" for value in np.asarray(matrix, np.float64).ravel())
