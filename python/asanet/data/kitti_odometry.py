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

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from .._atomic import PathLike
from .calibration import odometry_projection
from .images import IMAGE_EXTENSIONS, Size, folder_image_extension, read_depth_png, read_mask_png, resize_nearest
from .snippets import SnippetDataset, SnippetRecord, check_stride, read_split_lines, to_tensor_map
from .transforms import SnippetAugmentation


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


@dataclass(frozen=True)
class OdometrySplitEntry:
    """One line of an odometry split (Monodepth2's ``splits/odom``): ``<sequence> <frame> l|r``,
    e.g. ``8 1512 r``; ``camera`` 2 (``l``) or 3 (``r``), ``line`` its number in the file."""

    sequence: str
    frame: int
    camera: int
    line: int = 0

    def text(self) -> str:
        return f"{int(self.sequence)} {self.frame} {'l' if self.camera == 2 else 'r'}"


def read_odometry_split(split: Union[PathLike, Sequence[str]]) -> list[OdometrySplitEntry]:
    """Parses an odometry split file (path) or its lines; sequence numbers are zero-padded to two digits.

    Raises:
        ValueError: a malformed line (naming the file and line number).
        FileNotFoundError: the split file does not exist.
    """
    name, lines = read_split_lines(split)
    entries = []
    for number, tokens, line in lines:
        if len(tokens) != 3 or not tokens[0].isdigit() or not tokens[1].isdigit() or tokens[2] not in ("l", "r"):
            raise ValueError(
                f"{name}, line {number}: expected '<sequence> <frame> l|r' (e.g. '8 1512 r'), got {line!r}"
            )
        camera = 2 if tokens[2] == "l" else 3
        entries.append(OdometrySplitEntry(f"{int(tokens[0]):02d}", int(tokens[1]), camera, number))
    return entries


def _camera_list(camera: Union[int, Sequence[int]]) -> list[int]:
    cameras = [camera] if isinstance(camera, int) and not isinstance(camera, bool) else list(camera)
    if not cameras or any(isinstance(c, bool) or c not in (0, 1, 2, 3) for c in cameras):
        raise ValueError(f"camera must be 0, 1, 2 or 3 (or a list of them), got {camera!r}")
    return cameras


class KittiOdometryDataset(SnippetDataset):
    """Snippets of KITTI odometry sequences (or synthetic sequences in the same layout).

    Args:
        root: folder holding ``sequences/`` (and ``poses/``).
        sequences: sequence names (``"00"``, ``"09"``; ints are zero-padded) or None for all.
        camera: 2 (left colour, default) or 3, 0, 1, or a list of them (each camera's frames are
            snippets of their own: ``[2, 3]`` doubles the snippets, as Monodepth2's odometry split).
        size: output ``(width, height)``; default 640x192.
        stride: frames between ``I_t`` and its neighbours.
        load_ground_truth: add ``depth_gt`` / ``dynamic_mask_gt`` where the folders exist and
            ``prev_T_tgt`` / ``next_T_tgt`` where a poses file exists.
        augmentation, cache_dir: see :class:`~asanet.data.snippets.SnippetDataset`.
        split: instead of ``sequences`` and ``camera``, a split file (or its lines) in Monodepth2's
            odometry format, ``<sequence> <frame> l|r``: one snippet per line, its neighbours at
            ``frame ± stride`` (check them with :meth:`check_files`).
    """

    def __init__(
        self,
        root: PathLike,
        sequences: Optional[Sequence[Union[str, int]]] = None,
        camera: Union[int, Sequence[int]] = 2,
        size: Optional[Sequence[int]] = (640, 192),
        stride: int = 1,
        load_ground_truth: bool = True,
        augmentation: Optional[SnippetAugmentation] = None,
        cache_dir: Optional[PathLike] = None,
        split: Optional[Union[PathLike, Sequence[str]]] = None,
    ) -> None:
        super().__init__(size, augmentation, cache_dir)
        self.root = Path(root)
        sequences_folder = self.root / "sequences"
        if not sequences_folder.is_dir():
            raise FileNotFoundError(f"no 'sequences' folder in {self.root} (KITTI odometry layout expected)")
        cameras = _camera_list(camera)
        stride = check_stride(stride)
        self.load_ground_truth = bool(load_ground_truth)
        if split is not None:
            if sequences is not None:
                raise ValueError("give sequences or a split, not both")
            self._add_split(split, stride)
            return
        if sequences is None:
            names = sorted(p.name for p in sequences_folder.iterdir() if p.is_dir())
        else:
            names = [f"{s:02d}" if isinstance(s, int) else str(s) for s in sequences]
        if not names:
            raise ValueError(f"no sequences found in {sequences_folder}")
        self.sequences = names
        for name in names:
            for each_camera in cameras:
                self._add_sequence(name, each_camera, stride)

    def _sequence_poses(self, name: str, camera: int, frame_count: Optional[int]) -> Optional[np.ndarray]:
        """``w_T_c`` of camera ``camera`` of a sequence (None without a poses file or ground truth)."""
        poses_path = self.root / "poses" / f"{name}.txt"
        if not (self.load_ground_truth and poses_path.is_file()):
            return None
        from ..geometry import read_trajectory  # native module: imported only when poses exist

        world_T_camera = read_trajectory(poses_path).poses
        if frame_count is not None and len(world_T_camera) != frame_count:
            folder = self.root / "sequences" / name
            raise ValueError(f"{poses_path} has {len(world_T_camera)} poses but {folder} has {frame_count} frames")
        projection = odometry_projection(self.root / "sequences" / name / "calib.txt", camera)
        return world_T_camera @ camera_offset_pose(projection)

    def _extras(self, folder: Path, stem: str) -> dict:
        extras = {}
        if self.load_ground_truth:
            for key, subfolder in (("depth", "depth"), ("dynamic_mask", "dynamic_mask")):
                if (folder / subfolder).is_dir():
                    extras[key] = folder / subfolder / f"{stem}.png"
        return extras

    def _add_sequence(self, name: str, camera: int, stride: int) -> None:
        folder = self.root / "sequences" / name
        if not folder.is_dir():
            raise FileNotFoundError(f"sequence folder not found: {folder}")
        frames = sequence_frames(folder / f"image_{camera}")
        if len(frames) < 2 * stride + 1:
            raise ValueError(f"{folder / f'image_{camera}'} has {len(frames)} frames; a snippet needs {2 * stride + 1}")
        projection = odometry_projection(folder / "calib.txt", camera)
        world_T_camera = self._sequence_poses(name, camera, len(frames))
        for t in range(stride, len(frames) - stride):
            neighbours = (t - stride, t, t + stride)
            self.records.append(SnippetRecord(
                frames=tuple(frames[i] for i in neighbours),
                K=projection[:, :3],
                world_T_camera=None if world_T_camera is None else world_T_camera[list(neighbours)],
                extras=self._extras(folder, frames[t].stem),
                origin=f"sequence {name}",
            ))

    def _add_split(self, split: Union[PathLike, Sequence[str]], stride: int) -> None:
        name = str(split) if isinstance(split, (str, os.PathLike)) else "split lines"
        entries = read_odometry_split(split)
        self.sequences = sorted({entry.sequence for entry in entries})
        projections, poses, extensions = {}, {}, {}
        for entry in entries:
            folder = self.root / "sequences" / entry.sequence
            key = (entry.sequence, entry.camera)
            if key not in projections:
                if not folder.is_dir():
                    raise FileNotFoundError(f"{name}, line {entry.line}: sequence folder {folder} does not exist")
                projections[key] = odometry_projection(folder / "calib.txt", entry.camera)
                poses[key] = self._sequence_poses(entry.sequence, entry.camera, None)
                extensions[key] = folder_image_extension(folder / f"image_{entry.camera}")
            numbers = (entry.frame - stride, entry.frame, entry.frame + stride)
            frames = tuple(folder / f"image_{entry.camera}" / f"{n:06d}{extensions[key]}" for n in numbers)
            world_T_camera = poses[key]
            if world_T_camera is not None and not 0 <= min(numbers) <= max(numbers) < len(world_T_camera):
                if all(frame.is_file() for frame in frames):  # else check_files names the missing frame
                    raise ValueError(f"{name}, line {entry.line}: frame {max(numbers)} is beyond the "
                                     f"{len(world_T_camera)} poses of {self.root / 'poses' / f'{entry.sequence}.txt'}")
                world_T_camera = None
            self.records.append(SnippetRecord(
                frames=frames,
                K=projections[key][:, :3],
                world_T_camera=None if world_T_camera is None else world_T_camera[list(numbers)],
                extras=self._extras(folder, f"{entry.frame:06d}"),
                origin=f"{name}, line {entry.line}: '{entry.text()}'",
            ))

    def required_files(self, record: SnippetRecord) -> list[Path]:
        return [*super().required_files(record), *record.extras.values()]

    def ground_truth(self, record: SnippetRecord, original_size: Size, output_size: Size) -> dict:
        result = {}
        if "depth" in record.extras:
            depth = read_depth_png(record.extras["depth"])
            result["depth_gt"] = to_tensor_map(resize_nearest(depth, output_size))
        if "dynamic_mask" in record.extras:
            mask = read_mask_png(record.extras["dynamic_mask"])
            result["dynamic_mask_gt"] = to_tensor_map(resize_nearest(mask, output_size))
        return result


