"""Writers of tiny data in the exact layouts the trainer reads: KITTI raw (Monodepth2's layout of
the raw download: two dates, png and jpg drives, left and right cameras, Velodyne scans, OXTS
packets), KITTI odometry (sequences 00-10, both colour cameras, poses) and a folder of videos.

Imported by name (``from kitti_layouts import ...``): keep the module name unique among the tests.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

#: (width, height) of every fixture image.
IMAGE_SIZE = (96, 40)
FOCAL, CENTRE = 50.0, (47.3, 19.6)
#: Velodyne (x forward, y left, z up) -> camera (x right, y down, z forward).
VELO_TO_CAM_ROTATION = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
VELO_TO_CAM_TRANSLATION = np.array([0.1, -0.2, 0.3])

#: ``(date, drive, extension, frames, with Velodyne and OXTS)``: one drive per date is a training
#: drive; 2011_09_28_drive_0002 is one of the Eigen test drives.
RAW_DRIVES = (
    ("2011_09_26", "2011_09_26_drive_0001_sync", ".png", 8, True),
    ("2011_09_28", "2011_09_28_drive_0016_sync", ".jpg", 6, False),
    ("2011_09_28", "2011_09_28_drive_0002_sync", ".jpg", 4, False),
)
#: Frames of 2011_09_26_drive_0001 where the car stands (OXTS speed 0.2 m/s; 5 m/s elsewhere).
STATIC_FRAMES = (3,)


def matrix_line(key, values) -> str:
    return f"{key}: " + " ".join(f"{v:.12e}" for v in np.ravel(values))


def random_image(rng, size=IMAGE_SIZE) -> np.ndarray:
    width, height = size
    return rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)


def projection(camera: int) -> np.ndarray:
    """``P_rect_0c``: camera 3 sits 0.54 m right of camera 2 (KITTI's baseline)."""
    baseline = 0.0 if camera == 2 else -FOCAL * 0.54
    return np.array([[FOCAL, 0.0, CENTRE[0], baseline], [0.0, FOCAL, CENTRE[1], 0.0], [0.0, 0.0, 1.0, 0.0]])


def write_raw_calibration(date_folder: Path) -> None:
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02", matrix_line("R_rect_00", np.eye(3))]
    for camera in (0, 1, 2, 3):
        lines += [matrix_line(f"S_rect_0{camera}", IMAGE_SIZE), matrix_line(f"R_rect_0{camera}", np.eye(3)),
                  matrix_line(f"P_rect_0{camera}", projection(max(camera, 2)))]
    (date_folder / "calib_cam_to_cam.txt").write_text("\n".join(lines) + "\n")
    (date_folder / "calib_velo_to_cam.txt").write_text(
        "calib_time: 15-Mar-2012 11:37:16\n" + matrix_line("R", VELO_TO_CAM_ROTATION) + "\n"
        + matrix_line("T", VELO_TO_CAM_TRANSLATION) + "\ndelta_f: 0.0 0.0\ndelta_c: 0.0 0.0\n"
    )
    (date_folder / "calib_imu_to_velo.txt").write_text(
        "calib_time: 25-May-2012 16:47:16\n" + matrix_line("R", np.eye(3)) + "\n" + matrix_line("T", [0.8, -0.3, 0.8])
        + "\n"
    )


def velodyne_point(u: float, v: float, depth: float) -> np.ndarray:
    """A Velodyne point that camera 2 sees at pixel (u, v) + (1, 1) and camera depth ``depth``."""
    camera = np.array([(u + 1 - CENTRE[0]) / FOCAL * depth, (v + 1 - CENTRE[1]) / FOCAL * depth, depth])
    return VELO_TO_CAM_ROTATION.T @ (camera - VELO_TO_CAM_TRANSLATION)


def oxts_packet(speed: float) -> str:
    """An OXTS line (30 fields) with forward speed ``speed`` m/s (field 8)."""
    fields = [49.0, 8.4, 110.0, 0.01, 0.02, 1.5, speed, 0.1, speed, 0.0, 0.0] + [0.0] * 14 + [4, 10, 4, 4, 0]
    return " ".join(str(value) for value in fields) + "\n"


def write_raw_drive(root: Path, date: str, drive: str, extension: str, frames: int, sensors: bool, rng) -> None:
    folder = root / date / drive
    for camera in (0, 1, 2, 3):
        images = folder / f"image_0{camera}" / "data"
        images.mkdir(parents=True)
        (folder / f"image_0{camera}" / "timestamps.txt").write_text(
            "".join(f"2011-09-26 13:02:25.{964389445 + 103 * i}\n" for i in range(frames)))
        for frame in range(frames):
            image = random_image(rng)
            cv2.imwrite(str(images / f"{frame:010d}{extension}"), image[..., 0] if camera < 2 else image)
    if not sensors:
        return
    (folder / "velodyne_points" / "data").mkdir(parents=True)
    (folder / "oxts" / "data").mkdir(parents=True)
    for frame in range(frames):
        points = np.array([[*velodyne_point(30, 25, 7.0 + frame), 0.3], [*velodyne_point(60, 30, 20.0), 0.5],
                           [*velodyne_point(70, 28, 12.0), 0.5], [-5.0, 0.0, 0.0, 0.1]], dtype=np.float32)
        points.tofile(folder / "velodyne_points" / "data" / f"{frame:010d}.bin")
        speed = 0.2 if frame in STATIC_FRAMES else 5.0
        (folder / "oxts" / "data" / f"{frame:010d}.txt").write_text(oxts_packet(speed))


def write_kitti_raw(root: Path, seed: int = 0) -> Path:
    """A KITTI raw folder of :data:`RAW_DRIVES` (images of all four cameras, calibration per date)."""
    rng = np.random.default_rng(seed)
    for date, drive, extension, frames, sensors in RAW_DRIVES:
        if not (root / date).is_dir():
            (root / date).mkdir(parents=True)
            write_raw_calibration(root / date)
        write_raw_drive(root, date, drive, extension, frames, sensors, rng)
    return root


def write_raw_splits(folder: Path) -> tuple[Path, Path]:
    """Monodepth2-style ``train_files.txt`` (both dates, both cameras) and ``val_files.txt``
    (left camera of the drive with Velodyne scans), every neighbour present."""
    folder.mkdir(parents=True, exist_ok=True)
    train = folder / "train_files.txt"
    train.write_text("2011_09_26/2011_09_26_drive_0001_sync 1 l\n2011_09_26/2011_09_26_drive_0001_sync 2 r\n"
                     "2011_09_28/2011_09_28_drive_0016_sync 1 l\n2011_09_28/2011_09_28_drive_0016_sync 4 r\n"
                     "2011_09_26/2011_09_26_drive_0001_sync 4 l\n")
    val = folder / "val_files.txt"
    val.write_text("2011_09_26/2011_09_26_drive_0001_sync 5 l\n2011_09_26/2011_09_26_drive_0001_sync 6 l\n")
    return train, val


def write_odometry(root: Path, sequences: int = 11, frames: int = 4, seed: int = 1) -> Path:
    """KITTI odometry sequences ``00`` ... with ``image_2`` and ``image_3`` (png), ``calib.txt``
    (P0..P3, camera 3 0.54 m right) and ``poses/NN.txt`` (1 m forward per frame)."""
    rng = np.random.default_rng(seed)
    K = np.array([[FOCAL, 0.0, CENTRE[0]], [0.0, FOCAL, CENTRE[1]], [0.0, 0.0, 1.0]])
    (root / "poses").mkdir(parents=True)
    for number in range(sequences):
        folder = root / "sequences" / f"{number:02d}"
        for camera in (2, 3):
            (folder / f"image_{camera}").mkdir(parents=True)
            for frame in range(frames):
                cv2.imwrite(str(folder / f"image_{camera}" / f"{frame:06d}.png"), random_image(rng))
        offsets = {0: 0.0, 1: -0.54, 2: 0.06, 3: -0.48}
        (folder / "calib.txt").write_text("".join(
            matrix_line(f"P{c}", np.hstack([K, (K @ np.array([offsets[c], 0.0, 0.0]))[:, None]])) + "\n"
            for c in range(4)))
        (folder / "times.txt").write_text("".join(f"{0.1 * i:.6e}\n" for i in range(frames)))
        poses = "".join(f"1 0 0 {0.02 * i} 0 1 0 0 0 0 1 {1.0 * i}\n" for i in range(frames))
        (root / "poses" / f"{number:02d}.txt").write_text(poses)
    return root


def write_video(path: Path, frames, fps: float = 10.0) -> Path:
    """An MJPG ``.avi`` of RGB frames (``(H, W, 3)`` uint8, all one size)."""
    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (width, height))
    assert writer.isOpened(), "this OpenCV build cannot write MJPG video"
    writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 100)
    for frame in frames:
        writer.write(np.ascontiguousarray(frame[..., ::-1]))
    writer.release()
    return path


def write_video_folder(root: Path, seed: int = 3) -> Path:
    """A folder of videos: ``drive_a.avi`` (7 frames), ``drive_b.avi`` (5) and a frame folder
    ``walk`` (5 png frames), all 96x40."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True)
    write_video(root / "drive_a.avi", [random_image(rng) for _ in range(7)])
    write_video(root / "drive_b.avi", [random_image(rng) for _ in range(5)])
    (root / "walk").mkdir()
    for index in range(5):
        cv2.imwrite(str(root / "walk" / f"{index:05d}.png"), random_image(rng))
    (root / "notes.txt").write_text("not a video\n")
    return root
