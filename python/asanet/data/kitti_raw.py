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
from typing import Optional, Sequence, Union

import numpy as np

from .._atomic import PathLike
from .calibration import raw_projection
from .images import IMAGE_EXTENSIONS, Size, folder_image_extension, resize_sparse_depth
from .snippets import SnippetDataset, SnippetRecord, check_stride, read_split_lines, to_tensor_map
from .transforms import SnippetAugmentation
from .velodyne import velodyne_depth

SIDE_TO_CAMERA = {"l": 2, "r": 3}
CAMERA_TO_SIDE = {camera: side for side, camera in SIDE_TO_CAMERA.items()}


@dataclass(frozen=True)
class SplitEntry:
    """One split line: ``folder`` = ``<date>/<drive>``, ``frame`` number, ``camera`` 2 or 3, and
    the ``line`` number it was read from (1 = the first line; 0 = not from a file)."""

    folder: str
    frame: int
    camera: int
    line: int = 0

    @property
    def date(self) -> str:
        return self.folder.split("/")[0]

    @property
    def side(self) -> str:
        """``"l"`` or ``"r"``, as split files write the camera."""
        return CAMERA_TO_SIDE[self.camera]

    def text(self) -> str:
        """The entry as a split line, ``<date>/<drive> <frame> l|r``."""
        return f"{self.folder} {self.frame} {self.side}"


def read_split(split: Union[PathLike, Sequence[str]], root: Optional[PathLike] = None) -> list[SplitEntry]:
    """Parses a split file (path) or its lines; with ``root``, checks that every drive exists.

    Raises:
        ValueError: a malformed line (naming the file and line number).
        FileNotFoundError: the split file, or a drive folder named in it, does not exist.
    """
    name, lines = read_split_lines(split)
    entries = []
    for number, tokens, line in lines:
        if len(tokens) != 3 or tokens[2] not in SIDE_TO_CAMERA or not tokens[1].isdigit() or "/" not in tokens[0]:
            raise ValueError(f"{name}, line {number}: expected '<date>/<drive> <frame> l|r', got {line!r}")
        entry = SplitEntry(tokens[0].strip("/"), int(tokens[1]), SIDE_TO_CAMERA[tokens[2]], number)
        if root is not None and not (Path(root) / entry.folder).is_dir():
            raise FileNotFoundError(
                f"{name}, line {number}: drive folder {Path(root) / entry.folder} does not exist"
            )
        entries.append(entry)
    return entries


def split_name(split: Union[PathLike, Sequence[str]]) -> str:
    """How messages name a split: its path, or ``"split lines"`` for lines given directly."""
    return str(split) if isinstance(split, (str, os.PathLike)) else "split lines"


def raw_image_path(root: PathLike, folder: str, camera: int, frame: int, extension: str) -> Path:
    return Path(root) / folder / f"image_0{camera}" / "data" / f"{frame:010d}{extension}"


def raw_velodyne_path(root: PathLike, folder: str, frame: int) -> Path:
    return Path(root) / folder / "velodyne_points" / "data" / f"{frame:010d}.bin"


def detect_extension(root: PathLike, entry: SplitEntry) -> str:
    """``.png`` or ``.jpg``: whichever the split's target frame exists as, else whichever the
    drive's image folder holds (``.png`` if neither)."""
    for extension in IMAGE_EXTENSIONS:
        if raw_image_path(root, entry.folder, entry.camera, entry.frame, extension).is_file():
            return extension
    return folder_image_extension(raw_image_path(root, entry.folder, entry.camera, entry.frame, "").parent)


class KittiRawDataset(SnippetDataset):
    """Snippets of KITTI raw drives listed in a split file.

    Args:
        root: the KITTI raw folder (Monodepth2 layout).
        split: a split file path, or its lines.
        size: output ``(width, height)``; default 640x192.
        stride: frames between ``I_t`` and its neighbours.
        image_extension: ``".png"``, ``".jpg"`` or None to detect per drive.
        load_depth: add ``depth_gt`` from the Velodyne scan (docs/evaluation.md projection at the original
            size, then each point moved to the output pixel containing it, nearest kept), or from
            ``depth_maps`` where given; ``"available"``: from the scans that exist, an empty map
            (all 0: no ground truth, skipped by the depth metrics) for a line without one.
        depth_maps: ground-truth depth of each split line at the original size (metres, 0 = none),
            e.g. :func:`~asanet.data.ground_truth.ground_truth_for_split` of an exported file;
            None reads the Velodyne scans.
        augmentation, cache_dir: see :class:`~asanet.data.snippets.SnippetDataset`.

    A missing frame raises FileNotFoundError naming it when its snippet is loaded;
    :meth:`~asanet.data.snippets.SnippetDataset.check_files` finds them all beforehand, naming
    the split line that needs each.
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
        depth_maps: Optional[Sequence[np.ndarray]] = None,
    ) -> None:
        super().__init__(size, augmentation, cache_dir)
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"KITTI raw folder not found: {self.root}")
        if image_extension not in (None,) + IMAGE_EXTENSIONS:
            raise ValueError(f"image_extension must be '.png', '.jpg' or None, got {image_extension!r}")
        stride = check_stride(stride)
        self.split_name = split_name(split)
        self.entries = read_split(split, self.root)
        if load_depth not in (True, False, "available"):
            raise ValueError(f"load_depth must be True, False or 'available', got {load_depth!r}")
        self.scans_required = load_depth is True and depth_maps is None
        self.load_depth = bool(load_depth) or depth_maps is not None
        if depth_maps is not None and len(depth_maps) != len(self.entries):
            raise ValueError(
                f"depth_maps: expected one map per line of {self.split_name} ({len(self.entries)}), "
                f"got {len(depth_maps)}"
            )
        self.depth_maps = depth_maps
        projections: dict[tuple[str, int], np.ndarray] = {}
        extensions: dict[tuple[str, int], str] = {}
        for index, entry in enumerate(self.entries):
            calibration_key = (entry.date, entry.camera)
            if calibration_key not in projections:
                projections[calibration_key] = raw_projection(
                    self.root / entry.date / "calib_cam_to_cam.txt", entry.camera
                )
            drive_key = (entry.folder, entry.camera)
            if drive_key not in extensions:
                extensions[drive_key] = image_extension or detect_extension(self.root, entry)
            frames = tuple(
                raw_image_path(self.root, entry.folder, entry.camera, entry.frame + offset, extensions[drive_key])
                for offset in (-stride, 0, stride)
            )
            origin = f"{self.split_name}, line {entry.line}: '{entry.text()}'"
            self.records.append(SnippetRecord(frames, projections[calibration_key][:, :3],
                                              extras={"entry": entry, "index": index}, origin=origin))

    def required_files(self, record: SnippetRecord) -> list[Path]:
        files = list(super().required_files(record))
        if self.scans_required:
            entry: SplitEntry = record.extras["entry"]
            files.append(raw_velodyne_path(self.root, entry.folder, entry.frame))
        return files

    def ground_truth(self, record: SnippetRecord, original_size: Size, output_size: Size) -> dict:
        if not self.load_depth:
            return {}
        entry: SplitEntry = record.extras["entry"]
        scan = raw_velodyne_path(self.root, entry.folder, entry.frame)
        if self.depth_maps is not None:
            depth = np.asarray(self.depth_maps[record.extras["index"]], dtype=np.float32)
        elif self.scans_required or scan.is_file():
            depth = velodyne_depth(self.root / entry.date, scan, entry.camera)
        else:
            return {"depth_gt": to_tensor_map(np.zeros((output_size[1], output_size[0]), np.float32))}
        return {"depth_gt": to_tensor_map(resize_sparse_depth(depth, output_size))}
