"""Ground-truth depth from KITTI Velodyne scans (docs/evaluation.md, depth; Monodepth2's ``generate_depth_map``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import PathLike
from .calibration import velodyne_to_image


def read_velodyne_points(path: PathLike) -> np.ndarray:
    """``(N, 4)`` float32 points ``(x, y, z, reflectance)`` of a KITTI ``.bin`` scan."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Velodyne scan not found: {path}")
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size % 4:
        raise ValueError(f"Velodyne scan {path} is damaged: {raw.size * 4} bytes is not a whole number of points")
    return raw.reshape(-1, 4)


def project_velodyne(points: np.ndarray, velodyne_to_pixels: np.ndarray, image_shape: tuple[int, int]) -> np.ndarray:
    """Sparse ``(H, W)`` float32 depth map from Velodyne points (docs/evaluation.md, depth).

    ``image_shape`` is the ``(H, W)`` shape of the result (numpy order, unlike the
    ``(width, height)`` sizes elsewhere in the data package).

    Monodepth2's conventions: drop points behind the sensor (``x < 0``); project with the
    ``(3, 4)`` matrix; pixel = ``round(u) - 1, round(v) - 1`` (the MATLAB devkit's 1-based
    rounding, kept for comparable numbers); keep points inside the image; where several land on
    one pixel keep the nearest; depth = the forward distance ``x`` of the point. Points that
    project with a non-positive camera depth are dropped too.
    """
    height, width = image_shape
    points = np.asarray(points, dtype=np.float64)
    points = points[points[:, 0] >= 0]
    homogeneous = np.hstack([points[:, :3], np.ones((len(points), 1))])
    projected = homogeneous @ np.asarray(velodyne_to_pixels, np.float64).T
    in_front = projected[:, 2] > 0
    projected, forward = projected[in_front], points[in_front, 0]
    u = np.round(projected[:, 0] / projected[:, 2]) - 1
    v = np.round(projected[:, 1] / projected[:, 2]) - 1
    inside = (u >= 0) & (v >= 0) & (u < width) & (v < height)
    u, v, forward = u[inside].astype(np.int64), v[inside].astype(np.int64), forward[inside]
    nearest = np.full(height * width, np.inf)
    np.minimum.at(nearest, v * width + u, forward)
    nearest[~np.isfinite(nearest)] = 0.0
    return np.maximum(nearest, 0.0).reshape(height, width).astype(np.float32)


def velodyne_depth(calib_folder: PathLike, scan_path: PathLike, camera: int = 2) -> np.ndarray:
    """Ground-truth depth of camera ``camera`` (2 or 3) at its rectified size, from one scan."""
    matrix, (width, height) = velodyne_to_image(calib_folder, camera)
    return project_velodyne(read_velodyne_points(scan_path), matrix, (height, width))
