"""KITTI odometry layout (docs/evaluation.md, data), which the synthetic generator also writes.

Layout under ``root``::

    sequences/NN/image_2/000123.png   (or image_3, image_0, image_1; .png or .jpg)
    sequences/NN/calib.txt            P0..P3
    poses/NN.txt                      optional, w_T_c0 per frame (camera 0 for real KITTI)
    sequences/NN/depth/000123.png     optional, uint16 depth * 256 (synthetic data)
    sequences/NN/dynamic_mask/000123.png  optional, nonzero on moving objects (synthetic data)

KITTI's poses are those of camera 0; camera ``c``'s poses are derived from them with the fixed
offset in ``Pc = K [I | t_c]`` (``w_T_cc = w_T_c0 [I | -t_c]``), which is the identity for the
synthetic data (its ``P2`` has no offset).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from .._atomic import PathLike
from .calibration import odometry_projection
from .images import Size, read_depth_png, read_mask_png, resize_nearest
from .snippets import SnippetDataset, SnippetRecord, check_stride, to_tensor_map
from .transforms import SnippetAugmentation

IMAGE_EXTENSIONS = (".png", ".jpg")


def sequence_frames(folder: Path) -> list[Path]:
    """Image files of one camera folder, sorted by name."""
    if not folder.is_dir():
        raise FileNotFoundError(f"image folder not found: {folder}")
    return sorted(path for path in folder.iterdir() if path.suffix.lower() in IMAGE_EXTENSIONS)


def camera_offset_pose(projection: np.ndarray) -> np.ndarray:
    """``c0_T_cc`` (4, 4) of a rectified camera with projection ``P = K [I | t]`` (pure translation)."""
    K = projection[:, :3]
    translation = np.linalg.solve(K, projection[:, 3])  # X_c = X_0 + t
    c0_T_c = np.eye(4)
    c0_T_c[:3, 3] = -translation
    return c0_T_c


class KittiOdometryDataset(SnippetDataset):
    """Snippets of KITTI odometry sequences (or synthetic sequences in the same layout).

    Args:
        root: folder holding ``sequences/`` (and ``poses/``).
        sequences: sequence names (``"00"``, ``"09"``; ints are zero-padded) or None for all.
        camera: 2 (left colour, default) or 3, 0, 1.
        size: output ``(width, height)``; default 640x192.
        stride: frames between ``I_t`` and its neighbours.
        load_ground_truth: add ``depth_gt`` / ``dynamic_mask_gt`` where the folders exist and
            ``prev_T_tgt`` / ``next_T_tgt`` where a poses file exists.
        augmentation, cache_dir: see :class:`~asanet.data.snippets.SnippetDataset`.
    """

    def __init__(
        self,
        root: PathLike,
        sequences: Optional[Sequence[Union[str, int]]] = None,
        camera: int = 2,
        size: Optional[Sequence[int]] = (640, 192),
        stride: int = 1,
        load_ground_truth: bool = True,
        augmentation: Optional[SnippetAugmentation] = None,
        cache_dir: Optional[PathLike] = None,
    ) -> None:
        super().__init__(size, augmentation, cache_dir)
        self.root = Path(root)
        sequences_folder = self.root / "sequences"
        if not sequences_folder.is_dir():
            raise FileNotFoundError(f"no 'sequences' folder in {self.root} (KITTI odometry layout expected)")
        if camera not in (0, 1, 2, 3):
            raise ValueError(f"camera must be 0, 1, 2 or 3, got {camera!r}")
        stride = check_stride(stride)
        if sequences is None:
            names = sorted(p.name for p in sequences_folder.iterdir() if p.is_dir())
        else:
            names = [f"{s:02d}" if isinstance(s, int) else str(s) for s in sequences]
        if not names:
            raise ValueError(f"no sequences found in {sequences_folder}")
        self.sequences = names
        self.load_ground_truth = bool(load_ground_truth)
        for name in names:
            self._add_sequence(name, camera, stride)

    def _add_sequence(self, name: str, camera: int, stride: int) -> None:
        folder = self.root / "sequences" / name
        if not folder.is_dir():
            raise FileNotFoundError(f"sequence folder not found: {folder}")
        frames = sequence_frames(folder / f"image_{camera}")
        if len(frames) < 2 * stride + 1:
            raise ValueError(f"{folder / f'image_{camera}'} has {len(frames)} frames; a snippet needs {2 * stride + 1}")
        projection = odometry_projection(folder / "calib.txt", camera)
        world_T_camera = None
        poses_path = self.root / "poses" / f"{name}.txt"
        if self.load_ground_truth and poses_path.is_file():
            from ..geometry import read_trajectory  # native module: imported only when poses exist

            world_T_camera = read_trajectory(poses_path).poses
            if len(world_T_camera) != len(frames):
                raise ValueError(f"{poses_path} has {len(world_T_camera)} poses but {folder} has {len(frames)} frames")
            world_T_camera = world_T_camera @ camera_offset_pose(projection)
        depth_folder, mask_folder = folder / "depth", folder / "dynamic_mask"
        for t in range(stride, len(frames) - stride):
            neighbours = (t - stride, t, t + stride)
            extras = {}
            if self.load_ground_truth:
                stem = frames[t].stem + ".png"
                if depth_folder.is_dir():
                    extras["depth"] = depth_folder / stem
                if mask_folder.is_dir():
                    extras["dynamic_mask"] = mask_folder / stem
            self.records.append(SnippetRecord(
                frames=tuple(frames[i] for i in neighbours),
                K=projection[:, :3],
                world_T_camera=None if world_T_camera is None else world_T_camera[list(neighbours)],
                extras=extras,
            ))

    def ground_truth(self, record: SnippetRecord, original_size: Size, output_size: Size) -> dict:
        result = {}
        if "depth" in record.extras:
            depth = read_depth_png(record.extras["depth"])
            result["depth_gt"] = to_tensor_map(resize_nearest(depth, output_size))
        if "dynamic_mask" in record.extras:
            mask = read_mask_png(record.extras["dynamic_mask"])
            result["dynamic_mask_gt"] = to_tensor_map(resize_nearest(mask, output_size))
        return result
