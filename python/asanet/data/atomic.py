"""Atomic writes of the data package's files: PNG images and ``.npz`` archives.

Built on :mod:`asanet._atomic` (temporary file in the target folder, then ``os.replace``), whose
``write_bytes_atomic``, ``write_text_atomic``, ``write_json_atomic`` and ``PathLike`` are
re-exported here so that ``from asanet.data.atomic import write_text_atomic`` keeps working.
"""

from __future__ import annotations

import io

import cv2
import numpy as np

from .._atomic import PathLike, write_bytes_atomic, write_json_atomic, write_text_atomic

__all__ = [
    "PathLike",
    "write_bytes_atomic",
    "write_json_atomic",
    "write_npz_atomic",
    "write_png_atomic",
    "write_text_atomic",
]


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
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    write_bytes_atomic(path, buffer.getvalue())
