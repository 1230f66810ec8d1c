"""Decoding (OpenCV), resizing once, and an optional on-disk cache of resized frames.

Images are handled as ``uint8`` RGB ``(H, W, 3)`` arrays until the dataset turns them into float
tensors in [0, 1]. Sizes are ``(width, height)`` tuples, as OpenCV takes them.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from .._atomic import PathLike, write_npz_atomic

#: The frame formats the KITTI loaders read, the default first.
IMAGE_EXTENSIONS = (".png", ".jpg")

Size = tuple[int, int]


def _read_with_opencv(path: PathLike, flags: int, what: str) -> np.ndarray:
    """``cv2.imread`` with errors that name the file: FileNotFoundError, ValueError if undecodable."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    image = cv2.imread(str(path), flags)
    if image is None:
        raise ValueError(f"could not decode {what} {path} (corrupt or not an image)")
    return image


def read_image(path: PathLike) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB image; FileNotFoundError / ValueError name the file."""
    return cv2.cvtColor(_read_with_opencv(path, cv2.IMREAD_COLOR, "image"), cv2.COLOR_BGR2RGB)


def read_depth_png(path: PathLike) -> np.ndarray:
    """``(H, W)`` float32 depth in metres from a KITTI-style uint16 PNG (``value / 256``, 0 = none)."""
    raw = _read_with_opencv(path, cv2.IMREAD_UNCHANGED, "depth image")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise ValueError(f"depth image {path} must be a single-channel uint16 PNG, got {raw.dtype} {raw.shape}")
    return raw.astype(np.float32) / 256.0


def read_mask_png(path: PathLike) -> np.ndarray:
    """``(H, W)`` bool mask from a single-channel 8-bit PNG (nonzero = True)."""
    raw = _read_with_opencv(path, cv2.IMREAD_UNCHANGED, "mask image")
    if raw.ndim != 2:
        raise ValueError(f"mask image {path} must be single-channel, got shape {raw.shape}")
    return raw > 0


def image_size(image: np.ndarray) -> Size:
    """``(width, height)`` of an ``(H, W, ...)`` array."""
    return int(image.shape[1]), int(image.shape[0])


def resize_image(image: np.ndarray, size: Optional[Size]) -> np.ndarray:
    """Resizes to ``size = (width, height)``: area averaging when shrinking, bilinear when growing."""
    if size is None or image_size(image) == tuple(size):
        return image
    shrinking = size[0] < image.shape[1] and size[1] < image.shape[0]
    return cv2.resize(image, tuple(size), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)


def resize_nearest(array: np.ndarray, size: Optional[Size]) -> np.ndarray:
    """Nearest-neighbour resize of a dense map (depth, mask) to ``size = (width, height)``."""
    if size is None or image_size(array) == tuple(size):
        return array
    dtype = array.dtype
    source = array.astype(np.uint8) if dtype == np.bool_ else array
    resized = cv2.resize(source, tuple(size), interpolation=cv2.INTER_NEAREST)
    return resized.astype(dtype)


def resize_sparse_depth(depth: np.ndarray, size: Optional[Size]) -> np.ndarray:
    """Moves each valid (> 0) pixel of a sparse depth map to the output pixel that contains its
    centre (docs/conventions.md, intrinsics), keeping the nearest depth where several land on one pixel."""
    if size is None or image_size(depth) == tuple(size):
        return depth
    width, height = size
    rows, columns = np.nonzero(depth > 0)
    values = depth[rows, columns]
    scale_x, scale_y = width / depth.shape[1], height / depth.shape[0]
    u = np.round((columns + 0.5) * scale_x - 0.5).astype(np.int64).clip(0, width - 1)
    v = np.round((rows + 0.5) * scale_y - 0.5).astype(np.int64).clip(0, height - 1)
    nearest = np.full(height * width, np.inf, np.float64)
    np.minimum.at(nearest, v * width + u, values)
    nearest[~np.isfinite(nearest)] = 0.0
    return nearest.reshape(height, width).astype(depth.dtype)


class FrameCache:
    """On-disk cache of resized frames (``.npz`` per frame: the image and its original size).

    The key is the source's absolute path, size in bytes, modification time and the output size,
    so a changed source is decoded again. Entries are written atomically, so several
    ``DataLoader`` workers may share one folder.
    """

    def __init__(self, folder: PathLike) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def _entry(self, path: Path, size: Optional[Size]) -> Path:
        status = path.stat()
        key = f"{path.resolve()}|{status.st_size}|{status.st_mtime_ns}|{size}"
        return self.folder / (hashlib.sha1(key.encode()).hexdigest() + ".npz")

    def load(self, path: PathLike, size: Optional[Size]) -> tuple[np.ndarray, Size]:
        """Resized ``(H, W, 3)`` uint8 RGB frame and the original ``(width, height)``."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"image not found: {path}")
        entry = self._entry(path, size)
        if entry.is_file():
            try:
                with np.load(entry) as stored:
                    return stored["image"], (int(stored["size"][0]), int(stored["size"][1]))
            except (OSError, ValueError, KeyError):
                pass  # a damaged entry is rebuilt below
        image = read_image(path)
        original = image_size(image)
        resized = np.ascontiguousarray(resize_image(image, size))
        write_npz_atomic(entry, compressed=False, image=resized, size=np.array(original))
        return resized, original


def load_resized(path: PathLike, size: Optional[Size], cache: Optional[FrameCache] = None) -> tuple[np.ndarray, Size]:
    """Decodes ``path`` and resizes it once; returns the frame and its original ``(width, height)``."""
    if cache is not None:
        return cache.load(path, size)
    image = read_image(path)
    return resize_image(image, size), image_size(image)


def folder_image_extension(folder: Path) -> str:
    """The image extension of a camera folder's frames (the first frame found decides;
    ``.png`` if it holds none or does not exist)."""
    if folder.is_dir():
        for item in os.scandir(folder):
            suffix = Path(item.name).suffix.lower()
            if suffix in IMAGE_EXTENSIONS:
                return suffix
    return IMAGE_EXTENSIONS[0]
