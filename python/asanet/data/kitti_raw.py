"""KITTI raw in Monodepth2's layout, with split files, and Velodyne ground truth (docs/evaluation.md, depth and data).

Layout under ``root``::

    <date>/calib_cam_to_cam.txt, <date>/calib_velo_to_cam.txt
    <date>/<drive>/image_02/data/0000000123.png (or .jpg), image_03/... for the right camera
    <date>/<drive>/velodyne_points/data/0000000123.bin

Split files have one snippet per line: ``<date>/<drive> <frame> l|r`` (``l`` = ``image_02``,
``r`` = ``image_03``), e.g. ``2011_09_26/2011_09_26_drive_0002_sync 69 l``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Optional, Sequence, Union

import numpy as np

from .._atomic import PathLike
from .._validation import read_text
from .calibration import raw_projection
from .images import Size, resize_sparse_depth
from .snippets import SnippetDataset, SnippetRecord, check_stride, to_tensor_map
from .transforms import SnippetAugmentation
from .velodyne import velodyne_depth

SIDE_TO_CAMERA = {"l": 2, "r": 3}
IMAGE_EXTENSIONS = (".png", ".jpg")


@dataclass(frozen=True)
class SplitEntry:
    """One split line: ``folder`` = ``<date>/<drive>``, ``frame`` number, ``camera`` 2 or 3."""

    folder: str
    frame: int
    camera: int

    @property
    def date(self) -> str:
        return self.folder.split("/")[0]


def read_split(split: Union[PathLike, Sequence[str]], root: Optional[PathLike] = None) -> list[SplitEntry]:
    """Parses a split file (path) or its lines; with ``root``, checks that every drive exists.

    Raises:
        ValueError: a malformed line (naming the file and line number).
        FileNotFoundError: the split file, or a drive folder named in it, does not exist.
    """
    if isinstance(split, (str, os.PathLike)):
        source = Path(split)
        if not source.is_file():
            raise FileNotFoundError(f"split file not found: {source}")
        lines: Iterable[str] = read_text(source, "split file").splitlines()
        name = str(source)
    else:
        lines, name = list(split), "split lines"
    entries = []
    for number, line in enumerate(lines, start=1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) != 3 or tokens[2] not in SIDE_TO_CAMERA or not tokens[1].isdigit() or "/" not in tokens[0]:
            raise ValueError(f"{name}, line {number}: expected '<date>/<drive> <frame> l|r', got {line!r}")
        entry = SplitEntry(tokens[0].strip("/"), int(tokens[1]), SIDE_TO_CAMERA[tokens[2]])
        if root is not None and not (Path(root) / entry.folder).is_dir():
            raise FileNotFoundError(
                f"{name}, line {number}: drive folder {Path(root) / entry.folder} does not exist"
            )
        entries.append(entry)
    return entries


def raw_image_path(root: PathLike, folder: str, camera: int, frame: int, extension: str) -> Path:
    return Path(root) / folder / f"image_0{camera}" / "data" / f"{frame:010d}{extension}"


def raw_velodyne_path(root: PathLike, folder: str, frame: int) -> Path:
    return Path(root) / folder / "velodyne_points" / "data" / f"{frame:010d}.bin"


def detect_extension(root: PathLike, entry: SplitEntry) -> str:
    """``.png`` or ``.jpg``: whichever the split's target frame exists as (``.png`` if neither)."""
    for extension in IMAGE_EXTENSIONS:
        if raw_image_path(root, entry.folder, entry.camera, entry.frame, extension).is_file():
            return extension
    return IMAGE_EXTENSIONS[0]


class KittiRawDataset(SnippetDataset):
    """Snippets of KITTI raw drives listed in a split file.

    Args:
        root: the KITTI raw folder (Monodepth2 layout).
        split: a split file path, or its lines.
        size: output ``(width, height)``; default 640x192.
        stride: frames between ``I_t`` and its neighbours.
        image_extension: ``".png"``, ``".jpg"`` or None to detect per drive.
        load_depth: add ``depth_gt`` from the Velodyne scan (docs/evaluation.md projection at the original
            size, then each point moved to the output pixel containing it, nearest kept).
        augmentation, cache_dir: see :class:`~asanet.data.snippets.SnippetDataset`.

    A missing frame raises FileNotFoundError naming it when its snippet is loaded.
    """

    def __init__(
        self,
        root: PathLike,
        split: Union[PathLike, Sequence[str]],
        size: Optional[Sequence[int]] = (640, 192),
        stride: int = 1,
        image_extension: Optional[str] = None,
        load_depth: bool = False,
        augmentation: Optional[SnippetAugmentation] = None,
        cache_dir: Optional[PathLike] = None,
    ) -> None:
        super().__init__(size, augmentation, cache_dir)
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"KITTI raw folder not found: {self.root}")
        if image_extension not in (None,) + IMAGE_EXTENSIONS:
            raise ValueError(f"image_extension must be '.png', '.jpg' or None, got {image_extension!r}")
        stride = check_stride(stride)
        self.entries = read_split(split, self.root)
        self.load_depth = bool(load_depth)
        projections: dict[tuple[str, int], np.ndarray] = {}
        extensions: dict[tuple[str, int], str] = {}
        for entry in self.entries:
            calibration_key = (entry.date, entry.camera)
            if calibration_key not in projections:
                projections[calibration_key] = raw_projection(
                    self.root / entry.date / "calib_cam_to_cam.txt", entry.camera
                )
            drive_key = (entry.folder, entry.camera)
            if drive_key not in extensions:
                extensions[drive_key] = image_extension or detect_extension(self.root, entry)
            extension = extensions[drive_key]
            frames = tuple(
                raw_image_path(self.root, entry.folder, entry.camera, entry.frame + offset, extension)
                for offset in (-stride, 0, stride)
            )
            self.records.append(SnippetRecord(frames, projections[calibration_key][:, :3], extras={"entry": entry}))

    def ground_truth(self, record: SnippetRecord, original_size: Size, output_size: Size) -> dict:
        if not self.load_depth:
            return {}
        entry: SplitEntry = record.extras["entry"]
        depth = velodyne_depth(self.root / entry.date, raw_velodyne_path(self.root, entry.folder, entry.frame),
                               entry.camera)
        return {"depth_gt": to_tensor_map(resize_sparse_depth(depth, output_size))}
