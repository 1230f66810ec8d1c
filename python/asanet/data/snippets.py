"""The common part of all datasets: a snippet ``(I_{t-1}, I_t, I_{t+1})`` as a dict of tensors.

Every dataset yields, for sample ``i``:

=================== ================= ========================================================
key                 shape, dtype      meaning
=================== ================= ========================================================
``image_prev``      (3, H, W) float32 ``I_{t-1}`` in [0, 1], un-augmented (for the losses)
``image``           (3, H, W) float32 ``I_t`` (the target)
``image_next``      (3, H, W) float32 ``I_{t+1}``
``*_aug``           (3, H, W) float32 the same frames after colour jitter (for the networks;
                                      equal to the above when no jitter was drawn)
``K``               (3, 3) float32    intrinsics of the output size (docs/conventions.md)
``index``           () int64          ``i``
``flipped``         () bool           whether the snippet was flipped
``depth_gt``        (1, H, W) float32 target-frame depth in metres, 0 = none (if available)
``dynamic_mask_gt`` (1, H, W) float32 1 on moving objects (synthetic data)
``prev_T_tgt``      (4, 4) float32    true ``src_T_tgt`` of ``I_{t-1}`` (if poses are known)
``next_T_tgt``      (4, 4) float32    true ``src_T_tgt`` of ``I_{t+1}``
=================== ================= ========================================================

Frames are decoded with OpenCV and resized once to ``size = (width, height)`` (None keeps the
original size); a :class:`~asanet.data.images.FrameCache` folder can keep the resized frames.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Optional, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from .._atomic import PathLike
from .._validation import check_integer, check_size, read_text
from .images import FrameCache, Size, load_resized
from .transforms import AUGMENTED_KEYS, IMAGE_KEYS, SnippetAugmentation, scale_intrinsics


@dataclass(frozen=True)
class SnippetRecord:
    """Where the three frames of a snippet come from.

    Attributes:
        frames: keys of ``(t-1, t, t+1)`` understood by the dataset (file paths or frame numbers).
        K: ``(3, 3)`` intrinsics of the original frames.
        world_T_camera: ``(3, 4, 4)`` poses of the three frames, or None.
        extras: dataset-specific ground-truth sources of the target frame.
        origin: where the snippet was listed (``"split.txt, line 7: '...'"``, a sequence), for
            the messages about its files; None where the dataset found the frames itself.
    """

    frames: tuple
    K: np.ndarray
    world_T_camera: Optional[np.ndarray] = None
    extras: Optional[dict] = None
    origin: Optional[str] = None


#: At most this many missing files are named in one :class:`MissingFilesError`.
MISSING_FILES_NAMED = 5


class MissingFilesError(FileNotFoundError):
    """Files that the snippets of a dataset need do not exist (found before any is loaded).

    Attributes:
        missing: ``[(path, origin)]`` of every missing file, ``origin`` as in :class:`SnippetRecord`.
    """

    def __init__(self, missing: list[tuple[Path, Optional[str]]]) -> None:
        self.missing = missing
        named = "; ".join(
            f"{path}" + (f" (needed by {origin})" if origin else "") for path, origin in missing[:MISSING_FILES_NAMED]
        )
        more = len(missing) - MISSING_FILES_NAMED
        more_text = f"; and {more} more" if more > 0 else ""
        super().__init__(f"{len(missing)} file(s) that the snippets need are missing: {named}{more_text}")


def read_split_lines(split, what: str = "split file") -> tuple[str, list[tuple[int, list[str], str]]]:
    """The non-empty lines of a split (a file path, or its lines) as ``(number, tokens, line)``.

    Returns:
        The split's name for messages (the path, or ``"split lines"``) and its lines, numbered
        from 1 as in the file.

    Raises:
        FileNotFoundError: the split file does not exist.
    """
    if isinstance(split, (str, os.PathLike)):
        source = Path(split)
        if not source.is_file():
            raise FileNotFoundError(f"{what} not found: {source}")
        lines: Sequence[str] = read_text(source, what).splitlines()
        name = str(source)
    else:
        lines, name = [str(line) for line in split], "split lines"
    numbered = [(number, line.split(), line) for number, line in enumerate(lines, start=1) if line.strip()]
    return name, numbered


def existing_files(paths: Iterable[Path]) -> set[Path]:
    """Those of ``paths`` that exist as files, found by listing each folder once (fast on
    network file systems, where a ``stat`` per file is slow)."""
    listings: dict[Path, set[str]] = {}
    found = set()
    for path in paths:
        folder = path.parent
        if folder not in listings:
            try:
                listings[folder] = {entry.name for entry in os.scandir(folder) if entry.is_file()}
            except (FileNotFoundError, NotADirectoryError):
                listings[folder] = set()
        if path.name in listings[folder]:
            found.add(path)
    return found


def field_of_view(K: np.ndarray, size: Sequence[int]) -> tuple[float, float]:
    """Horizontal and vertical field of view, degrees, of an image of ``size = (W, H)`` pixels
    whose pixel centres sit at integer coordinates: its edges are at ``-0.5`` and ``W - 0.5``."""
    K = np.asarray(K, dtype=np.float64)
    width, height = size
    horizontal = np.arctan((K[0, 2] + 0.5) / K[0, 0]) + np.arctan((width - 0.5 - K[0, 2]) / K[0, 0])
    vertical = np.arctan((K[1, 2] + 0.5) / K[1, 1]) + np.arctan((height - 0.5 - K[1, 2]) / K[1, 1])
    return float(np.degrees(horizontal)), float(np.degrees(vertical))


def check_stride(stride: int) -> int:
    """Frames between ``I_t`` and its neighbours: an int >= 1."""
    return check_integer("stride", stride, 1)


def to_tensor_image(image: np.ndarray) -> torch.Tensor:
    """uint8 ``(H, W, 3)`` RGB -> float32 ``(3, H, W)`` in [0, 1]."""
    planar = image.transpose(2, 0, 1).astype(np.float32)  # numpy: no thread-pool start-up per call
    planar *= np.float32(1.0 / 255.0)
    return torch.from_numpy(planar)


def to_tensor_map(array: np.ndarray) -> torch.Tensor:
    """``(H, W)`` -> float32 ``(1, H, W)``."""
    return torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32))[None]


def source_T_target_poses(world_T_camera: np.ndarray) -> dict[str, torch.Tensor]:
    """``prev_T_tgt`` and ``next_T_tgt``, ``src_T_tgt = inv(w_T_src) w_T_tgt`` (docs/conventions.md, poses).

    Args:
        world_T_camera: ``(3, 4, 4)`` camera-to-world poses of ``(t-1, t, t+1)``.

    Returns:
        ``{"prev_T_tgt": (4, 4), "next_T_tgt": (4, 4)}`` float32 tensors.
    """
    from ..geometry import compose_poses, invert_pose  # the Eigen module: loaded only when poses exist

    world_T_prev, world_T_target, world_T_next = world_T_camera
    source_T_target = compose_poses(invert_pose(np.stack([world_T_prev, world_T_next])), world_T_target)
    return {
        "prev_T_tgt": torch.from_numpy(source_T_target[0].astype(np.float32)),
        "next_T_tgt": torch.from_numpy(source_T_target[1].astype(np.float32)),
    }


class SnippetDataset(Dataset):
    """Base class: subclasses fill ``self.records`` and may override :meth:`load_frame` and
    :meth:`ground_truth`.

    Args:
        size: output ``(width, height)``; None keeps each frame's own size.
        augmentation: a :class:`SnippetAugmentation`, or None for none (evaluation).
        cache_dir: folder for a cache of resized frames, or None.
    """

    def __init__(
        self,
        size: Optional[Sequence[int]] = (640, 192),
        augmentation: Optional[SnippetAugmentation] = None,
        cache_dir: Optional[PathLike] = None,
    ) -> None:
        self.size = None if size is None else check_size("size", size, minimum=2)
        if augmentation is not None and not isinstance(augmentation, SnippetAugmentation):
            raise TypeError(f"augmentation must be a SnippetAugmentation or None, got {type(augmentation).__name__}")
        self.augmentation = augmentation
        self.cache = FrameCache(cache_dir) if cache_dir is not None else None
        self.records: list[SnippetRecord] = []

    def __len__(self) -> int:
        return len(self.records)

    def load_frame(self, key) -> tuple[np.ndarray, Size]:
        """Resized uint8 RGB frame and its original ``(width, height)``; ``key`` is a path here."""
        return load_resized(Path(key), self.size, self.cache)

    def ground_truth(self, record: SnippetRecord, original_size: Size, output_size: Size) -> dict:
        """Extra entries (``depth_gt``, ``dynamic_mask_gt``) of the target frame; none by default."""
        return {}

    def required_files(self, record: SnippetRecord) -> Iterable[Path]:
        """The files loading ``record`` reads: its frames where they are paths (subclasses add
        their ground truth)."""
        return [Path(key) for key in record.frames if isinstance(key, (str, os.PathLike))]

    def check_files(self) -> None:
        """Checks that every file of every snippet exists, before any is loaded.

        Raises:
            MissingFilesError: naming the missing files (the first few) and, for each, the split
                line or sequence that needs it.
        """
        needed: dict[Path, Optional[str]] = {}
        for record in self.records:
            for path in self.required_files(record):
                needed.setdefault(path, record.origin)
        found = existing_files(needed)
        missing = [(path, origin) for path, origin in needed.items() if path not in found]
        if missing:
            raise MissingFilesError(missing)

    def camera(self, samples: int = 16) -> dict:
        """The camera as the networks see it: the intrinsics at the output size.

        Read from up to ``samples`` evenly spaced snippets (their target frames are decoded for
        the original size); the median of each entry is taken.

        Returns:
            ``{"size": [W, H] output, "image_size": [W0, H0] original (median), "K": (3, 3) list,
            pixels at the output size, "field_of_view_deg": [horizontal, vertical]}``.
        """
        if not self.records:
            raise ValueError("a dataset without snippets has no camera")
        count = min(len(self.records), max(1, int(samples)))
        chosen = sorted({round(i * (len(self.records) - 1) / max(count - 1, 1)) for i in range(count)})
        matrices, originals, output = [], [], None
        for index in chosen:
            record = self.records[index]
            image, original = self.load_frame(record.frames[1])
            output = (image.shape[1], image.shape[0])
            matrices.append(scale_intrinsics(record.K, original, output))
            originals.append(original)
        K = np.median(np.stack(matrices), axis=0)
        return {
            "size": [int(output[0]), int(output[1])],
            "image_size": [int(v) for v in np.median(np.array(originals), axis=0).round()],
            "K": K.tolist(),
            "field_of_view_deg": list(field_of_view(K, output)),
        }

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < len(self.records):
            raise IndexError(f"index {index} out of range for a dataset of {len(self.records)} snippets")
        record = self.records[index]
        frames = [self.load_frame(key) for key in record.frames]
        original_size = frames[1][1]
        output_size = (frames[1][0].shape[1], frames[1][0].shape[0])
        sample: dict = {}
        for key, augmented, (image, _) in zip(IMAGE_KEYS, AUGMENTED_KEYS, frames):
            if image.shape[:2] != frames[1][0].shape[:2]:
                raise ValueError(f"frames of snippet {index} differ in size: {record.frames}")
            sample[key] = to_tensor_image(image)
            sample[augmented] = sample[key]
        K = scale_intrinsics(record.K, original_size, output_size)
        sample["K"] = torch.from_numpy(K.astype(np.float32))
        sample["index"] = torch.tensor(index, dtype=torch.int64)
        sample["flipped"] = torch.tensor(False)
        if record.world_T_camera is not None:
            sample.update(source_T_target_poses(record.world_T_camera))
        sample.update(self.ground_truth(record, original_size, output_size))
        if self.augmentation is not None:
            sample = self.augmentation(sample)
        return sample
