"""Any video file, or a folder of frames, with user-given intrinsics.

The intrinsics describe the original frames: ``(fx, fy, cx, cy)``, a ``(3, 3)`` K, or the path of
an intrinsics file (see :func:`asanet.data.calibration.read_intrinsics_file`); they are scaled to
the output size like everything else (docs/conventions.md, intrinsics). A video file is decoded once, sequentially, when
the dataset is built, and its resized frames are kept in memory (``max_frames`` bounds that); a
folder of frames (``.png``, ``.jpg``, ``.jpeg``, ``.bmp``, sorted by name) is read lazily.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Sequence, Union

import cv2
import numpy as np

from .._atomic import PathLike
from .calibration import intrinsics_from_values, read_intrinsics_file
from .images import Size, image_size, resize_image
from .snippets import SnippetDataset, SnippetRecord, check_stride
from .transforms import SnippetAugmentation

FRAME_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp")


def resolve_intrinsics(intrinsics: Union[PathLike, Sequence[float], np.ndarray]) -> np.ndarray:
    """``(3, 3)`` K from ``fx fy cx cy``, a 3x3 matrix or an intrinsics file path."""
    if isinstance(intrinsics, (str, os.PathLike)):
        return read_intrinsics_file(intrinsics)
    try:
        values = np.asarray(intrinsics, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(
            f"intrinsics must be (fx, fy, cx, cy), a 3x3 K or a file path, got {type(intrinsics).__name__}"
        ) from None
    return intrinsics_from_values(values, "intrinsics")


def decode_video(path: Path, size: Optional[Size], max_frames: Optional[int]) -> tuple[list[np.ndarray], Size]:
    """Resized uint8 RGB frames of a video file and the original ``(width, height)``."""
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise ValueError(f"could not open video {path} (missing codec or not a video)")
        frames, original = [], None
        while max_frames is None or len(frames) < max_frames:
            ok, frame = capture.read()
            if not ok:
                break
            if original is None:
                original = image_size(frame)
            frames.append(resize_image(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB), size))
    finally:
        capture.release()
    if original is None:
        raise ValueError(f"could not read any frame from video {path}")
    return frames, original


class VideoDataset(SnippetDataset):
    """Snippets of a video file or a folder of frames.

    Args:
        source: a video file or a folder of frames.
        intrinsics: of the original frames (see the module docstring).
        size: output ``(width, height)``; default 640x192.
        stride: frames between ``I_t`` and its neighbours.
        max_frames: read at most this many frames (None: all).
        augmentation, cache_dir: see :class:`~asanet.data.snippets.SnippetDataset` (the cache
            applies to folders of frames).
    """

    def __init__(
        self,
        source: PathLike,
        intrinsics: Union[PathLike, Sequence[float], np.ndarray],
        size: Optional[Sequence[int]] = (640, 192),
        stride: int = 1,
        max_frames: Optional[int] = None,
        augmentation: Optional[SnippetAugmentation] = None,
        cache_dir: Optional[PathLike] = None,
    ) -> None:
        super().__init__(size, augmentation, cache_dir)
        stride = check_stride(stride)
        if max_frames is not None and (
            isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 3
        ):
            raise ValueError(f"max_frames must be None or an int >= 3, got {max_frames!r}")
        self.source = Path(source)
        K = resolve_intrinsics(intrinsics)
        self._decoded: Optional[list[np.ndarray]] = None
        if self.source.is_dir():
            keys: list = sorted(p for p in self.source.iterdir() if p.suffix.lower() in FRAME_EXTENSIONS)
            if max_frames is not None:
                keys = keys[:max_frames]
        elif self.source.is_file():
            self._decoded, self._original_size = decode_video(self.source, self.size, max_frames)
            keys = list(range(len(self._decoded)))
        else:
            raise FileNotFoundError(f"video file or frame folder not found: {self.source}")
        if len(keys) < 2 * stride + 1:
            raise ValueError(f"{self.source} has {len(keys)} frames; a snippet needs {2 * stride + 1}")
        for t in range(stride, len(keys) - stride):
            self.records.append(SnippetRecord((keys[t - stride], keys[t], keys[t + stride]), K))

    def load_frame(self, key) -> tuple[np.ndarray, Size]:
        if self._decoded is not None:
            return self._decoded[key], self._original_size
        return super().load_frame(key)
