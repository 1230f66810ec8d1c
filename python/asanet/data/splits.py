"""Split files derived from a KITTI raw folder: an Eigen-Zhou-style training split.

Zhou et al.'s split, which Monodepth2 ships as ``splits/eigen_zhou`` and the paper trains on
(Table 1), takes every frame of the KITTI raw drives except those of the 28 drives that Eigen et
al.'s test images come from, leaves out the frames where the car stands still, and holds out a
random tenth for validation. :func:`eigen_zhou_split` does the same from the folder itself:

- the drives: every ``<date>/<drive>`` with images, less :data:`EIGEN_TEST_DRIVES`;
- the frames: each whose neighbours at ``± stride`` exist, of each camera asked for;
- static frames: where the drive has ``oxts/data`` (the GPS/IMU packets of the KITTI raw
  download), a frame whose speed ``hypot(vf, vl)`` is below ``min_speed`` m/s is left out;
  without it every frame is kept;
- validation: a line goes to validation when the SHA-1 of its text falls in the first
  ``val_fraction`` of the hash range, so the choice is the same on every machine and does not
  move when drives are added.

The lines are not exactly Zhou's (his static frames come from a list, SfMLearner's
``static_frames.txt``, and his validation share from a seeded random draw), so a model trained on
it is comparable to, not identical with, one trained on Monodepth2's files; the test drives are
the same, so the Eigen test images stay unseen.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

from .._atomic import PathLike, write_text_atomic
from .images import IMAGE_EXTENSIONS
from .kitti_raw import SIDE_TO_CAMERA

#: The drives of Eigen et al.'s 697 test images (SfMLearner's ``test_scenes_eigen.txt``).
EIGEN_TEST_DRIVES = frozenset(
    [f"2011_09_26_drive_{n:04d}" for n in (2, 9, 13, 20, 23, 27, 29, 36, 46, 48, 52, 56, 59, 64, 84, 86, 93, 96,
                                             101, 106, 117)]
    + ["2011_09_28_drive_0002", "2011_09_29_drive_0071", "2011_09_30_drive_0016", "2011_09_30_drive_0018",
       "2011_09_30_drive_0027", "2011_10_03_drive_0027", "2011_10_03_drive_0047"]
)

#: A KITTI raw date folder: ``2011_09_26``.
DATE_PATTERN = re.compile(r"\d{4}_\d{2}_\d{2}")
#: Fields of an OXTS packet (``oxts/data/0000000123.txt``): forward and leftward speed, m/s.
OXTS_FORWARD_SPEED, OXTS_LEFTWARD_SPEED = 8, 9


@dataclass
class DerivedSplit:
    """The lines of a derived split and what was left out.

    Attributes:
        train, val: split lines, ``<date>/<drive> <frame> l|r``.
        drives: the drives taken; test_drives: the Eigen test drives found and left out.
        static_frames: lines left out because the car stood still.
        without_speed: drives without ``oxts/data``, whose frames were all kept.
    """

    train: list
    val: list
    drives: list
    test_drives: list
    static_frames: int
    without_speed: list


def drive_name(folder: str) -> str:
    """``2011_09_26/2011_09_26_drive_0002_sync`` -> ``2011_09_26_drive_0002``."""
    name = folder.rstrip("/").split("/")[-1]
    return name[: -len("_sync")] if name.endswith("_sync") else name


def raw_drives(root: PathLike) -> list[str]:
    """The ``<date>/<drive>`` folders of a KITTI raw folder that hold an ``image_02`` or ``image_03``."""
    root = Path(root)
    drives = []
    for date in sorted(p for p in root.iterdir() if p.is_dir() and DATE_PATTERN.fullmatch(p.name)):
        for drive in sorted(p for p in date.iterdir() if p.is_dir()):
            if any((drive / f"image_0{camera}" / "data").is_dir() for camera in (2, 3)):
                drives.append(f"{date.name}/{drive.name}")
    return drives


def frame_numbers(folder: Path) -> list[int]:
    """The frame numbers of a KITTI raw ``image_0c/data`` folder (``0000000123.png`` -> 123)."""
    if not folder.is_dir():
        return []
    numbers = []
    for item in os.scandir(folder):
        stem, suffix = os.path.splitext(item.name)
        if suffix.lower() in IMAGE_EXTENSIONS and stem.isdigit():
            numbers.append(int(stem))
    return sorted(numbers)


def frame_speed(drive: Path, frame: int) -> Optional[float]:
    """The car's horizontal speed (m/s) at a frame from its OXTS packet, None where there is none."""
    packet = drive / "oxts" / "data" / f"{frame:010d}.txt"
    try:
        values = packet.read_text(encoding="utf-8").split()
        return math.hypot(float(values[OXTS_FORWARD_SPEED]), float(values[OXTS_LEFTWARD_SPEED]))
    except (OSError, ValueError, IndexError):
        return None


def goes_to_validation(line: str, val_fraction: float) -> bool:
    """Whether ``line`` falls in the validation share: the first 64 bits of its SHA-1 below
    ``val_fraction`` of their range."""
    digest = int.from_bytes(hashlib.sha1(line.encode()).digest()[:8], "big")
    return digest < val_fraction * 2**64


def eigen_zhou_split(
    root: PathLike,
    stride: int = 1,
    sides: Sequence[str] = ("l", "r"),
    val_fraction: float = 0.1,
    min_speed: float = 1.0,
    progress: Optional[Callable[[int, int], None]] = None,
) -> DerivedSplit:
    """An Eigen-Zhou-style training and validation split of a KITTI raw folder (module docstring).

    Args:
        root: the KITTI raw folder (Monodepth2's layout).
        stride: a line's neighbours ``frame ± stride`` must exist.
        sides: the cameras, ``"l"`` (``image_02``) and/or ``"r"`` (``image_03``).
        val_fraction: the share of lines held out, in [0, 1).
        min_speed: frames slower than this (m/s, from ``oxts/data``) are static and left out;
            0 keeps every frame.
        progress: called with ``(drives done, drives)``.

    Raises:
        FileNotFoundError: ``root`` is not a folder.
        ValueError: bad arguments, or no line at all (no drive outside the test drives).
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"KITTI raw folder not found: {root}")
    if not sides or any(side not in SIDE_TO_CAMERA for side in sides):
        raise ValueError(f"sides must be 'l' and/or 'r', got {sides!r}")
    if not 0 <= val_fraction < 1:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
    if not min_speed >= 0:
        raise ValueError(f"min_speed must be >= 0 (m/s), got {min_speed!r}")
    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise ValueError(f"stride must be an int >= 1, got {stride!r}")
    all_drives = raw_drives(root)
    if not all_drives:
        raise ValueError(f"{root}: no KITTI raw drives (folders <date>/<drive>/image_02/data or image_03/data)")
    split = DerivedSplit([], [], [], [], 0, [])
    for done, folder in enumerate(all_drives, start=1):
        if drive_name(folder) in EIGEN_TEST_DRIVES:
            split.test_drives.append(folder)
        else:
            split.drives.append(folder)
            _add_drive(split, root, folder, stride, sides, val_fraction, min_speed)
        if progress is not None:
            progress(done, len(all_drives))
    if not split.train and not split.val:
        raise ValueError(
            f"{root}: no training frames ({len(all_drives)} drives with images, {len(split.test_drives)} of them "
            f"Eigen test drives; a frame needs its neighbours at ±{stride})"
        )
    return split


def _add_drive(split: DerivedSplit, root: Path, folder: str, stride: int, sides, val_fraction, min_speed) -> None:
    """Adds the lines of one drive to ``split``."""
    drive = root / folder
    has_speed = (drive / "oxts" / "data").is_dir() and min_speed > 0
    if not has_speed and min_speed > 0:
        split.without_speed.append(folder)
    static: dict[int, bool] = {}
    for side in sides:
        numbers = frame_numbers(drive / f"image_0{SIDE_TO_CAMERA[side]}" / "data")
        present = set(numbers)
        for frame in numbers:
            if frame - stride not in present or frame + stride not in present:
                continue
            if has_speed:
                if frame not in static:
                    speed = frame_speed(drive, frame)
                    static[frame] = speed is not None and speed < min_speed
                if static[frame]:
                    split.static_frames += 1
                    continue
            line = f"{folder} {frame} {side}"
            (split.val if goes_to_validation(line, val_fraction) else split.train).append(line)


def write_split_files(folder: PathLike, split: DerivedSplit) -> tuple[Path, Path]:
    """Writes ``train_files.txt`` and ``val_files.txt`` (Monodepth2's names) into ``folder``, atomically."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = folder / "train_files.txt", folder / "val_files.txt"
    for path, lines in zip(paths, (split.train, split.val)):
        write_text_atomic(path, "".join(f"{line}\n" for line in lines))
    return paths


def is_kitti_raw(root: PathLike) -> bool:
    """Whether ``root`` looks like a KITTI raw folder: a date folder with ``calib_cam_to_cam.txt``."""
    root = Path(root)
    if not root.is_dir():
        return False
    return any(
        p.is_dir() and DATE_PATTERN.fullmatch(p.name) and (p / "calib_cam_to_cam.txt").is_file() for p in root.iterdir()
    )

