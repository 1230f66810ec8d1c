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
from .kitti_raw import raw_velodyne_path, read_split
from .velodyne import velodyne_depth

GROUND_TRUTH_CAMERA = 2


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
