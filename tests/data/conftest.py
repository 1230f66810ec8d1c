"""Tiny fixtures in the exact KITTI raw and odometry layouts, and a tiny synthetic dataset."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset
from kitti_layouts import write_kitti_raw, write_odometry, write_raw_splits, write_video_folder

RAW_DATE = "2011_09_26"
RAW_DRIVE = "2011_09_26_drive_0001_sync"
RAW_SIZE = (96, 40)  # (width, height) of the fixture's rectified images
RAW_FOCAL = 50.0
RAW_CENTRE = (47.3, 19.6)
#: Velodyne (x forward, y left, z up) -> camera (x right, y down, z forward).
VELO_TO_CAM_ROTATION = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
VELO_TO_CAM_TRANSLATION = np.array([0.1, -0.2, 0.3])

SYNTHETIC_CONFIG = SyntheticConfig(sequences=1, frames=6, width=256, height=96, movers=6, seed=3)


def matrix_line(key, values):
    return f"{key}: " + " ".join(f"{v:.12e}" for v in np.ravel(values))


def random_image(rng, size):
    width, height = size
    return rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)


def raw_projection_matrix(camera):
    baseline = 0.0 if camera == 2 else -RAW_FOCAL * 0.54
    return np.array([
        [RAW_FOCAL, 0.0, RAW_CENTRE[0], baseline],
        [0.0, RAW_FOCAL, RAW_CENTRE[1], 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ])


def write_raw_calibration(date_folder: Path, with_p_rect_02=True):
    lines = ["calib_time: 09-Jan-2012 13:57:47", matrix_line("R_rect_00", np.eye(3))]
    for camera in (2, 3):
        if camera == 2 and not with_p_rect_02:
            continue
        lines.append(matrix_line(f"S_rect_0{camera}", RAW_SIZE))
        lines.append(matrix_line(f"P_rect_0{camera}", raw_projection_matrix(camera)))
    (date_folder / "calib_cam_to_cam.txt").write_text("\n".join(lines) + "\n")
    (date_folder / "calib_velo_to_cam.txt").write_text(
        "calib_time: 15-Mar-2012 11:37:16\n"
        + matrix_line("R", VELO_TO_CAM_ROTATION) + "\n"
        + matrix_line("T", VELO_TO_CAM_TRANSLATION) + "\n"
        + "delta_f: 0.0 0.0\ndelta_c: 0.0 0.0\n"
    )


def velodyne_point_for_pixel(u, v, depth):
    """A Velodyne point whose camera-2 projection is pixel (u, v) + (1, 1) at camera depth ``depth``
    (the devkit's ``round - 1`` convention then lands it on (u, v))."""
    camera = np.array([(u + 1 - RAW_CENTRE[0]) / RAW_FOCAL * depth, (v + 1 - RAW_CENTRE[1]) / RAW_FOCAL * depth, depth])
    return VELO_TO_CAM_ROTATION.T @ (camera - VELO_TO_CAM_TRANSLATION)


@pytest.fixture
def kitti_raw(tmp_path):
    """A KITTI raw folder: one drive, frames 0-5 of image_02 (.png) and image_03 (.jpg), scans, split."""
    rng = np.random.default_rng(0)
    root = tmp_path / "kitti_raw"
    date_folder = root / RAW_DATE
    drive = date_folder / RAW_DRIVE
    for camera, extension in ((2, ".png"), (3, ".jpg")):
        folder = drive / f"image_0{camera}" / "data"
        folder.mkdir(parents=True)
        for frame in range(6):
            cv2.imwrite(str(folder / f"{frame:010d}{extension}"), random_image(rng, RAW_SIZE))
    write_raw_calibration(date_folder)
    velodyne = drive / "velodyne_points" / "data"
    velodyne.mkdir(parents=True)
    for frame in range(6):
        points = np.array([
            [*velodyne_point_for_pixel(10, 5, 7.0 + frame), 0.3],
            [*velodyne_point_for_pixel(60, 30, 20.0), 0.5],
            [*velodyne_point_for_pixel(60, 30, 12.0), 0.5],  # same pixel, nearer: kept
            [-5.0, 0.0, 0.0, 0.1],  # behind the sensor: dropped
            [*velodyne_point_for_pixel(500, 30, 9.0), 0.2],  # outside the image: dropped
        ], dtype=np.float32)
        points.tofile(velodyne / f"{frame:010d}.bin")
    split = tmp_path / "split.txt"
    split.write_text(f"{RAW_DATE}/{RAW_DRIVE} 1 l\n{RAW_DATE}/{RAW_DRIVE} 3 r\n")
    return root, split


ODOMETRY_SIZE = (80, 32)
ODOMETRY_K = np.array([[60.0, 0.0, 39.2], [0.0, 58.0, 15.7], [0.0, 0.0, 1.0]])
ODOMETRY_CAMERA_2_OFFSET = np.array([0.06, 0.0, 0.0])  # t_2 of P2 = K [I | t_2]


def odometry_poses(count):
    poses = np.tile(np.eye(4), (count, 1, 1))
    for i in range(count):
        angle = 0.02 * i
        poses[i, :3, :3] = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
        poses[i, :3, 3] = [0.1 * i, 0.01 * i, 1.0 * i]
    return poses


@pytest.fixture
def kitti_odometry(tmp_path):
    """A KITTI odometry folder: sequence 00 with 5 frames of image_2, calib.txt and poses/00.txt."""
    rng = np.random.default_rng(1)
    root = tmp_path / "kitti_odometry"
    sequence = root / "sequences" / "00"
    (sequence / "image_2").mkdir(parents=True)
    for frame in range(5):
        cv2.imwrite(str(sequence / "image_2" / f"{frame:06d}.png"), random_image(rng, ODOMETRY_SIZE))
    lines = []
    for camera in range(4):
        offset = ODOMETRY_CAMERA_2_OFFSET if camera == 2 else np.zeros(3)
        lines.append(matrix_line(f"P{camera}", np.hstack([ODOMETRY_K, (ODOMETRY_K @ offset)[:, None]])))
    (sequence / "calib.txt").write_text("\n".join(lines) + "\n")
    (root / "poses").mkdir()
    (root / "poses" / "00.txt").write_text(
        "".join(" ".join(repr(float(v)) for v in pose[:3].ravel()) + "\n" for pose in odometry_poses(5))
    )
    return root


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory):
    """The tiny synthetic dataset of :data:`SYNTHETIC_CONFIG`, written once per test session."""
    root = tmp_path_factory.mktemp("synthetic")
    write_synthetic_dataset(root, SYNTHETIC_CONFIG)
    return root


@pytest.fixture
def raw_layout(tmp_path):
    """KITTI raw in the download's layout (two dates, png and jpg drives, four cameras, Velodyne and
    OXTS for one drive; see kitti_layouts.RAW_DRIVES) and Monodepth2-style split files."""
    root = write_kitti_raw(tmp_path / "kitti_raw")
    train, val = write_raw_splits(tmp_path / "splits" / "eigen_zhou")
    return root, train, val


@pytest.fixture
def odometry_layout(tmp_path):
    """KITTI odometry sequences 00-10 (image_2 and image_3, calib.txt, poses)."""
    return write_odometry(tmp_path / "kitti_odometry")


@pytest.fixture
def video_layout(tmp_path):
    """A folder of two MJPG videos, a frame folder and a stray text file (kitti_layouts.write_video_folder)."""
    return write_video_folder(tmp_path / "videos")
