"""Eigen-split ground-truth depth, exported once to an ``.npz`` (docs/evaluation.md, depth).

The file holds ``depth_00000``, ``depth_00001``, ... (float32 ``(H, W)`` metres, 0 = no point, at
each drive's rectified image size, camera 2 as in Monodepth2's ``export_gt_depth``) and
``split_lines`` (the split's lines, in order). Read it with :func:`load_ground_truth_depth`;
no pickled objects are involved.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional, Sequence, Union

import numpy as np

from .._atomic import PathLike, write_npz_atomic
from .kitti_raw import SplitEntry, raw_velodyne_path, read_split
from .velodyne import velodyne_depth

GROUND_TRUTH_CAMERA = 2
#: The file name Monodepth2 gives the exported ground truth, beside the split file.
GROUND_TRUTH_NAME = "gt_depths.npz"


def export_ground_truth_depth(
    root: PathLike,
    split: Union[PathLike, Sequence[str]],
    out: PathLike,
    progress: Optional[Callable[[int, int], None]] = None,
) -> Path:
    """Projects the Velodyne scan of every split line and writes all maps to ``out`` atomically."""
    root = Path(root)
    entries = read_split(split, root)
    if not entries:
        raise ValueError(f"split {split} has no lines")
    arrays = {}
    for number, entry in enumerate(entries):
        arrays[f"depth_{number:05d}"] = velodyne_depth(
            root / entry.date, raw_velodyne_path(root, entry.folder, entry.frame), GROUND_TRUTH_CAMERA
        )
        if progress is not None:
            progress(number + 1, len(entries))
    lines = [f"{e.folder} {e.frame:010d} {'l' if e.camera == 2 else 'r'}" for e in entries]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_npz_atomic(out, split_lines=np.array(lines), **arrays)
    return out


def load_ground_truth_depth(path: PathLike) -> list[np.ndarray]:
    """The depth maps of an exported file, in split order."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"ground-truth depth file not found: {path}")
    with np.load(path, allow_pickle=False) as stored:
        keys = sorted(key for key in stored.files if key.startswith("depth_"))
        if not keys:
            raise ValueError(f"{path} holds no 'depth_NNNNN' arrays (not written by export_ground_truth_depth)")
        return [stored[key] for key in keys]


def exported_split_lines(path: PathLike) -> Optional[list[str]]:
    """The ``split_lines`` an exported file was written from (None if it has none)."""
    with np.load(path, allow_pickle=False) as stored:
        return [str(line) for line in stored["split_lines"]] if "split_lines" in stored.files else None


def ground_truth_for_split(path: PathLike, entries: Sequence[SplitEntry], split_name: str) -> list[np.ndarray]:
    """The depth maps of an exported file, checked against the split they are to be used with.

    Args:
        path: the ``.npz`` of :func:`export_ground_truth_depth`.
        entries: the split's lines (:func:`~asanet.data.kitti_raw.read_split`).
        split_name: how messages name the split (its path).

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: another number of maps, a file exported from another split (the first
            differing entry named), or a right-camera line (the exported maps are camera 2's).
    """
    path = Path(path)
    ground_truth = load_ground_truth_depth(path)
    if len(ground_truth) != len(entries):
        raise ValueError(f"{path} holds {len(ground_truth)} depth maps but {split_name} lists {len(entries)} images")
    exported_lines = exported_split_lines(path)
    for number, entry in enumerate(entries, start=1):
        if exported_lines is not None:
            folder, frame = exported_lines[number - 1].split()[:2]
            if folder != entry.folder or int(frame) != entry.frame:
                raise ValueError(
                    f"{path} was exported from another split: its entry {number} is {exported_lines[number - 1]!r}, "
                    f"{split_name} line {entry.line or number} is '{entry.folder} {entry.frame}'"
                )
        if entry.camera != GROUND_TRUTH_CAMERA:
            raise ValueError(
                f"{split_name}, line {entry.line or number}: a right-camera line ('{entry.text()}'), but {path} holds "
                "camera 2's depth (as Monodepth2's export); validate on left-camera lines or on the Velodyne scans"
            )
    return ground_truth
