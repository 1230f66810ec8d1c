"""Atomic file writes: write a temporary file in the target folder, then ``os.replace`` it.

A reader never sees a half-written file, and an interrupted run leaves either the old file or
the new one (plus, at worst, a ``.tmp`` file beside it).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Union

import cv2
import numpy as np

PathLike = Union[str, os.PathLike]


def write_bytes_atomic(path: PathLike, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically (the parent folder must exist)."""
    path = Path(path)
    descriptor, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(descriptor, "wb") as handle:
            handle.write(data)
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def write_text_atomic(path: PathLike, text: str) -> None:
    """Writes ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_png_atomic(path: PathLike, image: np.ndarray) -> None:
    """Writes a ``uint8``/``uint16`` image (``(H, W)`` or ``(H, W, 3)`` in OpenCV's BGR order) as PNG."""
    if image.dtype not in (np.uint8, np.uint16):
        raise TypeError(f"image must be uint8 or uint16 for PNG, got {image.dtype} (writing {path})")
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"OpenCV could not encode a PNG image for {path}")
    write_bytes_atomic(path, encoded.tobytes())


def write_npz_atomic(path: PathLike, **arrays: np.ndarray) -> None:
    """Writes arrays as a compressed ``.npz`` atomically (``path`` should end in ``.npz``)."""
    import io

    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    write_bytes_atomic(path, buffer.getvalue())
