"""Video files and folders of frames, with user-given intrinsics.

The intrinsics describe the original frames: ``(fx, fy, cx, cy)``, a ``(3, 3)`` K, or the path of
an intrinsics file (see :func:`asanet.data.calibration.read_intrinsics_file`); they are scaled to
the output size like everything else (docs/conventions.md, intrinsics). For several videos an
intrinsics file may instead hold one line per video, ``NAME: fx fy cx cy`` (or 9 numbers, a K),
``NAME`` being the video's file name (``drive1.mp4``), its stem (``drive1``) or a frame folder's
name (:func:`intrinsics_per_source`).

A folder of frames (``.png``, ``.jpg``, ``.jpeg``, ``.bmp``, sorted by name) is read lazily. A
video file is decoded once, sequentially: without a cache folder its resized frames are kept in
memory (``max_frames`` bounds that); with one (:func:`decode_to_cache`) they are written there
as PNG files at the output size, each atomically and a manifest last, so that later datasets
(and later runs) read them from the cache instead of decoding the video again.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Callable, Optional, Sequence, Union

import cv2
import numpy as np

from .._atomic import PathLike, write_json_atomic, write_png_atomic
from .calibration import intrinsics_from_values, read_calibration_file, read_intrinsics_file
from .images import FrameCache, Size, image_size, load_resized, read_image, resize_image
from .snippets import SnippetDataset, SnippetRecord, check_stride
from .transforms import SnippetAugmentation

FRAME_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp")
#: File suffixes taken for videos in a folder of videos (anything OpenCV's FFmpeg reads may be
#: given as a single ``source``).
VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv", ".flv", ".ts")
#: The manifest a complete cached decode ends with.
MANIFEST_NAME = "frames.json"

ProgressCallback = Callable[[int, int], None]
IntrinsicsSpec = Union[PathLike, Sequence[float], np.ndarray]


def resolve_intrinsics(intrinsics: IntrinsicsSpec) -> np.ndarray:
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


def intrinsics_per_source(intrinsics: IntrinsicsSpec, names: Sequence[str]) -> dict[str, np.ndarray]:
    """The K of each source (video file or frame folder) named in ``names``.

    ``intrinsics`` is one K for all (values, a matrix or a single-camera intrinsics file), or a
    file with a line ``NAME: numbers`` per source, ``NAME`` its file name or stem.

    Raises:
        ValueError: a source the file has no line for (naming both), or bad numbers.
    """
    if isinstance(intrinsics, (str, os.PathLike)):
        path = Path(intrinsics)
        entries = read_calibration_file(path)
        single = not entries or any(key in entries for key in ("K", "P2", "P_rect_02"))
        if not single:
            table = {}
            for name in names:
                key = name if name in entries else Path(name).stem if Path(name).stem in entries else None
                if key is None:
                    raise ValueError(
                        f"{path}: no intrinsics for {name!r} (a line '{name}: fx fy cx cy' or "
                        f"'{Path(name).stem}: ...'; it has {', '.join(sorted(entries))})"
                    )
                table[name] = intrinsics_from_values(entries[key], f"{path} ('{key}:')")
            return table
    K = resolve_intrinsics(intrinsics)
    return {name: K for name in names}


def frame_files(folder: Path) -> list[Path]:
    """The frames of a folder (:data:`FRAME_EXTENSIONS`), sorted by name."""
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in FRAME_EXTENSIONS)


def list_sources(root: PathLike) -> list[Path]:
    """The videos and frame folders that ``root`` stands for.

    ``root`` may be a video file, a folder of frames, or a folder holding video files
    (:data:`VIDEO_EXTENSIONS`) and folders of frames, taken in name order.

    Raises:
        FileNotFoundError: ``root`` does not exist.
        ValueError: ``root`` holds no video and no frames.
    """
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise FileNotFoundError(f"video file or folder not found: {root}")
    if frame_files(root):
        return [root]
    sources = []
    for item in sorted(root.iterdir()):
        if item.name.startswith("."):
            continue
        if item.is_file() and item.suffix.lower() in VIDEO_EXTENSIONS:
            sources.append(item)
        elif item.is_dir() and frame_files(item):
            sources.append(item)
    if not sources:
        raise ValueError(
            f"{root} holds no videos ({', '.join(VIDEO_EXTENSIONS)}) and no folders of frames "
            f"({', '.join(FRAME_EXTENSIONS)})"
        )
    return sources


def _open_video(path: Path) -> cv2.VideoCapture:
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        capture.release()
        raise ValueError(f"could not open video {path} (missing codec or not a video)")
    return capture


def decode_video(path: Path, size: Optional[Size], max_frames: Optional[int]) -> tuple[list[np.ndarray], Size]:
    """Resized uint8 RGB frames of a video file and the original ``(width, height)``."""
    capture = _open_video(path)
    try:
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


def cache_folder(cache_dir: PathLike, video: Path, size: Optional[Size], max_frames: Optional[int]) -> Path:
    """Where :func:`decode_to_cache` keeps a video's frames: named by the video's absolute path,
    byte size and modification time and the output size, so a changed video is decoded again."""
    status = video.stat()
    key = f"{video.resolve()}|{status.st_size}|{status.st_mtime_ns}|{size}|{max_frames}"
    return Path(cache_dir) / f"{video.stem[:40]}-{hashlib.sha1(key.encode()).hexdigest()[:16]}"


def _read_manifest(folder: Path, video: Path) -> Optional[dict]:
    """The manifest of a complete decode of ``video`` in ``folder``, or None."""
    try:
        manifest = json.loads((folder / MANIFEST_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if manifest.get("source") != str(video.resolve()) or not isinstance(manifest.get("frames"), int):
        return None
    return manifest


def decode_to_cache(
    video: PathLike,
    cache_dir: PathLike,
    size: Optional[Size],
    max_frames: Optional[int] = None,
    progress: Optional[ProgressCallback] = None,
) -> tuple[Path, dict]:
    """Decodes a video once into ``cache_dir`` (PNG frames at ``size``); later calls reuse them.

    Every frame file is written atomically and the manifest (:data:`MANIFEST_NAME`: the source,
    the frame count, the original and output sizes) last, so an interrupted decode is redone and
    processes sharing the folder never read a partial frame.

    Args:
        video: the video file.
        cache_dir: the cache folder (created if needed).
        size: output ``(width, height)``, None for the original size.
        max_frames: decode at most this many frames (None: all).
        progress: called with ``(frames done, frames expected)`` while decoding.

    Returns:
        The video's cache folder and its manifest.
    """
    video = Path(video)
    folder = cache_folder(cache_dir, video, size, max_frames)
    manifest = _read_manifest(folder, video)
    if manifest is not None:
        return folder, manifest
    folder.mkdir(parents=True, exist_ok=True)
    capture = _open_video(video)
    expected = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    if max_frames is not None:
        expected = min(expected, max_frames) if expected > 0 else max_frames
    count, original = 0, None
    try:
        while max_frames is None or count < max_frames:
            ok, frame = capture.read()
            if not ok:
                break
            original = original or image_size(frame)
            write_png_atomic(folder / f"{count:06d}.png", resize_image(frame, size))  # BGR, as PNG stores it
            count += 1
            if progress is not None:
                progress(count, max(expected, count + 1))
    finally:
        capture.release()
    if original is None:
        raise ValueError(f"could not read any frame from video {video}")
    if progress is not None:
        progress(count, count)
    manifest = {"source": str(video.resolve()), "frames": count, "original_size": list(original),
                "size": None if size is None else list(size)}
    write_json_atomic(folder / MANIFEST_NAME, manifest)
    return folder, manifest


class _FolderFrames:
    """Loads the frames of a folder, resized (through a :class:`FrameCache` when given)."""

    def __init__(self, size: Optional[Size], cache_dir: Optional[Path]) -> None:
        self.size, self.cache_dir, self.cache = size, cache_dir, None

    def __call__(self, path: Path) -> tuple[np.ndarray, Size]:
        if self.cache_dir is not None and self.cache is None:
            self.cache = FrameCache(self.cache_dir)  # created on first use: building a dataset writes nothing
        return load_resized(path, self.size, self.cache)


class _CachedFrames:
    """Loads the frames :func:`decode_to_cache` wrote (already at the output size)."""

    def __init__(self, original: Size) -> None:
        self.original = original

    def __call__(self, path: Path) -> tuple[np.ndarray, Size]:
        return read_image(path), self.original


class _DecodedFrames:
    """Serves the frames of a video decoded into memory."""

    def __init__(self, frames: list, original: Size) -> None:
        self.frames, self.original = frames, original

    def __call__(self, index: int) -> tuple[np.ndarray, Size]:
        return self.frames[index], self.original


class _FrameSources(SnippetDataset):
    """Snippets of several frame sources; a record's keys are ``(source index, frame key)``.

    ``video_cache``: where videos are decoded once (None: in memory); ``folder_cache``: a
    :class:`FrameCache` folder for the frames of frame folders (None: read directly).
    """

    def __init__(self, size, augmentation, stride: int, video_cache: Optional[PathLike],
                 folder_cache: Optional[PathLike]) -> None:
        super().__init__(size, augmentation, None)
        self.stride = check_stride(stride)
        self.video_cache = None if video_cache is None else Path(video_cache)
        self.folder_cache = None if folder_cache is None else Path(folder_cache)
        self.sources: list[Path] = []
        self._loaders: list[Callable] = []

    def _add_source(self, source: Path, K: np.ndarray, max_frames: Optional[int],
                    progress: Optional[ProgressCallback]) -> None:
        if source.is_dir():
            keys: list = frame_files(source)[:max_frames] if max_frames else frame_files(source)
            loader: Callable = _FolderFrames(self.size, self.folder_cache)
        elif self.video_cache is not None:
            folder, manifest = decode_to_cache(source, self.video_cache, self.size, max_frames, progress)
            keys = [folder / f"{index:06d}.png" for index in range(manifest["frames"])]
            loader = _CachedFrames(tuple(manifest["original_size"]))
        else:
            decoded, original = decode_video(source, self.size, max_frames)
            keys = list(range(len(decoded)))
            loader = _DecodedFrames(decoded, original)
        if len(keys) < 2 * self.stride + 1:
            raise ValueError(f"{source} has {len(keys)} frames; a snippet needs {2 * self.stride + 1}")
        index = len(self.sources)
        self.sources.append(source)
        self._loaders.append(loader)
        for t in range(self.stride, len(keys) - self.stride):
            frames = tuple((index, keys[i]) for i in (t - self.stride, t, t + self.stride))
            self.records.append(SnippetRecord(frames, K, origin=f"{source}, frame {t}"))

    def load_frame(self, key) -> tuple[np.ndarray, Size]:
        source, frame = key
        return self._loaders[source](frame)

    def required_files(self, record: SnippetRecord) -> list[Path]:
        return [frame for _, frame in record.frames if isinstance(frame, Path)]


class VideoDataset(_FrameSources):
    """Snippets of a video file or a folder of frames.

    Args:
        source: a video file or a folder of frames.
        intrinsics: of the original frames (see the module docstring).
        size: output ``(width, height)``; default 640x192.
        stride: frames between ``I_t`` and its neighbours.
        max_frames: read at most this many frames (None: all).
        augmentation: see :class:`~asanet.data.snippets.SnippetDataset`.
        cache_dir: a cache folder: a video is decoded into it once (:func:`decode_to_cache`), a
            folder's resized frames are kept there (:class:`~asanet.data.images.FrameCache`);
            None keeps a decoded video in memory.
        progress: called with ``(frames done, frames expected)`` while a video is decoded.
    """

    def __init__(
        self,
        source: PathLike,
        intrinsics: IntrinsicsSpec,
        size: Optional[Sequence[int]] = (640, 192),
        stride: int = 1,
        max_frames: Optional[int] = None,
        augmentation: Optional[SnippetAugmentation] = None,
        cache_dir: Optional[PathLike] = None,
        progress: Optional[ProgressCallback] = None,
    ) -> None:
        super().__init__(size, augmentation, stride, video_cache=cache_dir, folder_cache=cache_dir)
        if max_frames is not None and (
            isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 3
        ):
            raise ValueError(f"max_frames must be None or an int >= 3, got {max_frames!r}")
        self.source = Path(source)
        K = resolve_intrinsics(intrinsics)
        if not self.source.exists():
            raise FileNotFoundError(f"video file or frame folder not found: {self.source}")
        self._add_source(self.source, K, max_frames, progress)


class VideoFolderDataset(_FrameSources):
    """Snippets of every video and frame folder of a folder (:func:`list_sources`), or of some.

    Args:
        root: a folder of videos and frame folders (or one video, or one frame folder).
        intrinsics: one K for all, or a file with a line per source (:func:`intrinsics_per_source`).
        names: the sources to take, by file name or stem (None: all).
        size, stride, augmentation: see :class:`VideoDataset`.
        cache_dir: where videos are decoded once (:func:`decode_to_cache`); None keeps them in
            memory. Frame folders are read directly.
        progress: called with ``(source name, frames done, frames expected)`` while decoding.
    """

    def __init__(
        self,
        root: PathLike,
        intrinsics: IntrinsicsSpec,
        names: Optional[Sequence[str]] = None,
        size: Optional[Sequence[int]] = (640, 192),
        stride: int = 1,
        augmentation: Optional[SnippetAugmentation] = None,
        cache_dir: Optional[PathLike] = None,
        progress: Optional[Callable[[str, int, int], None]] = None,
    ) -> None:
        super().__init__(size, augmentation, stride, video_cache=cache_dir, folder_cache=None)
        self.root = Path(root)
        sources = select_sources(list_sources(self.root), names, self.root)
        table = intrinsics_per_source(intrinsics, [source.name for source in sources])
        for source in sources:
            report = None if progress is None else (lambda done, total, name=source.name: progress(name, done, total))
            self._add_source(source, table[source.name], None, report)
        self.names = [source.name for source in sources]


def source_name_matches(source: Path, name: str) -> bool:
    """Whether ``name`` designates ``source``: its file name or its stem."""
    return name in (source.name, source.stem)


def select_sources(sources: Sequence[Path], names: Optional[Sequence[str]], root: Path) -> list[Path]:
    """The ``sources`` that ``names`` designate, in the order of ``names`` (all when None).

    Raises:
        ValueError: a name that designates no source, or several.
    """
    if names is None:
        return list(sources)
    chosen = []
    for name in names:
        matches = [source for source in sources if source_name_matches(source, str(name))]
        if len(matches) != 1:
            found = ", ".join(source.name for source in sources)
            problem = "no video or frame folder" if not matches else "several sources"
            raise ValueError(f"{problem} named {name!r} in {root} (found {found})")
        chosen.append(matches[0])
    return chosen
