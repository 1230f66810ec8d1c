"""Atomic file writes: write a temporary file in the target folder, then ``os.replace`` it.

A reader never sees a half-written file, and an interrupted run leaves either the old file or
the new one (plus, at worst, a hidden ``.<name>.<random>.tmp`` file beside it, which
:func:`remove_stale_temporaries` deletes). :func:`open_atomic` streams large files (checkpoints)
and fsyncs them. The parent folder must exist. Files get the permissions of an ordinary
``open(path, "w")`` (``0o666`` less the umask), not the owner-only ``0o600`` of
:func:`tempfile.mkstemp`.

Only the standard library is imported, so every part of the package (and the benchmarks) can
use these helpers without pulling in torch or OpenCV.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import secrets
from pathlib import Path
from typing import Any, BinaryIO, Iterator, Union

PathLike = Union[str, os.PathLike]

_TEMPORARY_NAME_TRIES = 100


def _create_temporary_beside(path: Path) -> tuple[int, Path]:
    """Creates (exclusively) a new hidden file in ``path``'s folder; returns its descriptor and path."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(_TEMPORARY_NAME_TRIES):
        temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            return os.open(temporary, flags, 0o666), temporary
        except FileExistsError:
            continue
    raise FileExistsError(f"could not create a temporary file beside {path} ({_TEMPORARY_NAME_TRIES} names taken)")


def write_bytes_atomic(path: PathLike, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically, replacing any existing file.

    Args:
        path: the file to write; its folder must exist.
        data: the complete new content.
    """
    path = Path(path)
    descriptor, temporary = _create_temporary_beside(path)
    try:
        with os.fdopen(descriptor, "wb") as handle:
            handle.write(data)
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


@contextlib.contextmanager
def open_atomic(path: PathLike, mode: str = "wb") -> Iterator[BinaryIO]:
    """Opens a hidden temporary beside ``path`` for streaming writes; replaces ``path`` at the end.

    On normal exit of the ``with`` block the file is flushed, ``os.fsync``-ed and
    ``os.replace``-d over ``path``, then the folder is fsync-ed (best effort, so the rename
    itself survives a power cut). On any exception raised in the block or while finishing
    (e.g. ``OSError(errno.ENOSPC)`` from a full disk) the temporary is deleted and the
    exception re-raised: an existing ``path`` is left untouched. A process killed mid-write
    leaves ``path`` untouched plus the temporary (see :func:`remove_stale_temporaries`).

    Do not close the yielded file inside the block.

    Args:
        path: the file to write; its folder must exist.
        mode: ``"wb"``, the only mode (binary, whole-file replacement).

    Yields:
        A buffered binary file object open for writing.

    Example:
        >>> with open_atomic(folder / "weights.pt") as handle:  # doctest: +SKIP
        ...     torch.save(state, handle)
    """
    if mode != "wb":
        raise ValueError(f"open_atomic({str(path)!r}): mode must be 'wb', got {mode!r}")
    path = Path(path)
    descriptor, temporary = _create_temporary_beside(path)
    try:
        try:
            handle = os.fdopen(descriptor, "wb")
        except BaseException:
            os.close(descriptor)
            raise
        with handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise
    _fsync_folder(path.parent)


def _fsync_folder(folder: Path) -> None:
    """Flushes ``folder``'s entries (a rename) to disk where the platform allows; never raises."""
    try:
        descriptor = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)


def remove_stale_temporaries(path: PathLike) -> list[Path]:
    """Deletes the hidden temporaries that interrupted atomic writes of ``path`` left behind.

    Only names of the form ``.<name>.<8 hex digits>.tmp`` beside ``path`` are touched. Call it
    only while no other process is writing ``path`` (it would delete that writer's temporary).

    Args:
        path: the target file (it need not exist); a missing folder means nothing to delete.

    Returns:
        The temporaries deleted.
    """
    path = Path(path)
    pattern = re.compile(rf"\.{re.escape(path.name)}\.[0-9a-f]{{8}}\.tmp")
    removed = []
    try:
        candidates = list(path.parent.iterdir())
    except FileNotFoundError:
        return removed
    for candidate in candidates:
        if pattern.fullmatch(candidate.name):
            with contextlib.suppress(FileNotFoundError):
                candidate.unlink()
                removed.append(candidate)
    return removed


def write_text_atomic(path: PathLike, text: str) -> None:
    """Writes ``text`` (UTF-8, newlines as given) to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, +-inf) replaced by ``None``, recursively.

    JSON has no NaN or infinity; ``null`` is what readers of the files expect for "undefined"
    (e.g. a t_err over a trajectory too short for any segment). Dict keys become strings and
    tuples become lists, as :func:`json.dumps` would make them.
    """
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(key): json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    return value


def write_json_atomic(path: PathLike, data: Any, *, indent: int = 2) -> None:
    """Writes ``data`` as JSON (non-finite floats as ``null``, then a newline) atomically.

    Args:
        path: the file to write; its folder must exist.
        data: dicts, lists, strings, numbers, booleans and None.
        indent: spaces per nesting level.

    Raises:
        TypeError: ``data`` holds a value JSON cannot represent (e.g. a numpy array).
    """
    text = json.dumps(json_safe(data), indent=indent, allow_nan=False)
    write_text_atomic(path, text + "\n")


def write_png_atomic(path: PathLike, image: Any) -> None:
    """Writes a ``uint8``/``uint16`` numpy image (``(H, W)`` or ``(H, W, 3)`` in OpenCV's BGR order) as PNG.

    OpenCV and numpy are imported only when a PNG is written.
    """
    import cv2
    import numpy as np

    if image.dtype not in (np.uint8, np.uint16):
        raise TypeError(f"image must be uint8 or uint16 for PNG, got {image.dtype} (writing {path})")
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"OpenCV could not encode a PNG image for {path}")
    write_bytes_atomic(path, encoded.tobytes())


def write_npz_atomic(path: PathLike, *, compressed: bool = True, **arrays: Any) -> None:
    """Writes numpy arrays as an ``.npz`` atomically (``path`` should end in ``.npz``).

    Args:
        path: the file to write; its folder must exist.
        compressed: deflate the arrays (``np.savez_compressed``) or store them (``np.savez``,
            faster to read back).
        arrays: the arrays, by the names they get in the file.
    """
    import io

    import numpy as np

    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    write_bytes_atomic(path, buffer.getvalue())


def write_npy_atomic(path: PathLike, array: Any) -> None:
    """Writes one numpy array as an ``.npy`` atomically (``np.load(path)`` reads it back)."""
    import io

    import numpy as np

    buffer = io.BytesIO()
    np.save(buffer, np.asarray(array), allow_pickle=False)
    write_bytes_atomic(path, buffer.getvalue())
