"""Writes synthetic sequences in the KITTI odometry layout (plus exact depth and masks).

Layout under ``out``::

    sequences/NN/image_2/000000.png       colour (8-bit RGB)
    sequences/NN/depth/000000.png         uint16, depth * 256 (KITTI depth benchmark); 0 = no depth
                                          (the sky, and anything beyond 255.99 m)
    sequences/NN/dynamic_mask/000000.png  uint8, 255 where a car that moves on its own is seen
                                          (also while a crossing car waits in its side
                                          street), else 0
    sequences/NN/calib.txt                P0..P3 (P2 = K [I | 0]: camera 2 *is* the posed camera;
                                          P1/P3 add KITTI's 0.54 m stereo baseline)
    sequences/NN/times.txt                timestamps, 0.1 s apart
    poses/NN.txt                          w_T_ci per frame, world = first camera (docs/conventions.md)

Every file is written atomically. Frames are pure functions of (config, sequence, frame), so
the files are identical for the same seed whatever the number of worker processes (on the same
numpy/OpenCV build: their interpolation and PNG encoding define the last bit).
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable, Optional

import cv2
import numpy as np

from ..._atomic import PathLike, write_png_atomic, write_text_atomic
from ..._validation import check_integer
from ..calibration import format_calibration_line
from .renderer import RenderedFrame
from .sequence import SyntheticConfig, SyntheticSequence

#: Largest depth a uint16 PNG holds at 1/256 m resolution.
MAX_STORED_DEPTH = 65535 / 256.0
STEREO_BASELINE = 0.54

ProgressCallback = Callable[[int, int], None]


def depth_to_png(depth: np.ndarray) -> np.ndarray:
    """``(H, W)`` metres -> uint16 ``round(depth * 256)``; 0 (no depth) for 0 and out-of-range values."""
    scaled = np.round(np.asarray(depth, np.float64) * 256.0)
    return np.where((scaled > 0) & (scaled <= 65535), scaled, 0).astype(np.uint16)


def image_to_png(image: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` RGB float in [0, 1] -> uint8 BGR (OpenCV order)."""
    rgb = np.round(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)


def sequence_folder(out: PathLike, index: int) -> Path:
    return Path(out) / "sequences" / f"{index:02d}"


def write_frame(folder: Path, frame: int, rendered: RenderedFrame) -> None:
    name = f"{frame:06d}.png"
    write_png_atomic(folder / "image_2" / name, image_to_png(rendered.image))
    write_png_atomic(folder / "depth" / name, depth_to_png(rendered.depth))
    write_png_atomic(folder / "dynamic_mask" / name, rendered.dynamic_mask.astype(np.uint8) * 255)


def write_sequence_metadata(out: PathLike, sequence: SyntheticSequence) -> None:
    """``calib.txt``, ``times.txt`` and ``poses/NN.txt`` of one sequence."""
    folder = sequence_folder(out, sequence.index)
    K = sequence.K
    centred = np.hstack([K, np.zeros((3, 1))])
    shifted = np.hstack([K, np.array([[-K[0, 0] * STEREO_BASELINE], [0.0], [0.0]])])
    lines = [format_calibration_line(f"P{c}", P) for c, P in enumerate((centred, shifted, centred, shifted))]
    write_text_atomic(folder / "calib.txt", "\n".join(lines) + "\n")
    write_text_atomic(folder / "times.txt", "".join(f"{0.1 * i:.6e}\n" for i in range(len(sequence))))
    from ...geometry import write_trajectory  # native module: imported only when writing

    write_trajectory(Path(out) / "poses" / f"{sequence.index:02d}.txt", sequence.world_T_camera())


_worker_sequences: dict[tuple, SyntheticSequence] = {}


def _render_and_write(config: SyntheticConfig, out: str, index: int, frames: list[int]) -> int:
    key = (config, index)
    if key not in _worker_sequences:
        _worker_sequences.clear()
        _worker_sequences[key] = SyntheticSequence(config, index)
    sequence = _worker_sequences[key]
    folder = sequence_folder(out, index)
    for frame in frames:
        write_frame(folder, frame, sequence.render(frame))
    return len(frames)


def _worker_init() -> None:
    cv2.setNumThreads(1)


def write_synthetic_dataset(
    out: PathLike,
    config: SyntheticConfig = SyntheticConfig(),
    workers: int = 1,
    progress: Optional[ProgressCallback] = None,
) -> Path:
    """Renders and writes every sequence of ``config`` under ``out`` (created if needed).

    Args:
        out: output folder (KITTI odometry layout, see the module docstring).
        config: what to generate.
        workers: processes rendering frames in parallel (1 renders in this process).
        progress: called as ``progress(frames_done, frames_total)`` after each chunk of frames.

    Returns:
        ``Path(out)``.
    """
    if not isinstance(config, SyntheticConfig):
        raise TypeError(f"config must be a SyntheticConfig, got {type(config).__name__}")
    check_integer("workers", workers, 1)
    out = Path(out)
    total = config.sequences * config.frames
    for index in range(config.sequences):
        folder = sequence_folder(out, index)
        for child in ("image_2", "depth", "dynamic_mask"):
            (folder / child).mkdir(parents=True, exist_ok=True)
    (out / "poses").mkdir(parents=True, exist_ok=True)

    done = 0
    chunk = max(1, min(8, config.frames // (4 * workers)))  # several chunks per worker: balanced
    tasks = [(index, list(range(start, min(config.frames, start + chunk))))
             for index in range(config.sequences) for start in range(0, config.frames, chunk)]
    if workers == 1:
        for index in range(config.sequences):
            write_sequence_metadata(out, SyntheticSequence(config, index))
        for index, frames in tasks:
            done += _render_and_write(config, str(out), index, frames)
            if progress is not None:
                progress(done, total)
        _worker_sequences.clear()
        return out
    # "spawn", not "fork": a forked child inherits OpenCV's and torch's thread pools in whatever
    # state the parent left them and can deadlock on its first parallel call.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_worker_init) as pool:
        futures = [pool.submit(_render_and_write, config, str(out), index, frames) for index, frames in tasks]
        for index in range(config.sequences):
            write_sequence_metadata(out, SyntheticSequence(config, index))
        for future in futures:
            done += future.result()
            if progress is not None:
                progress(done, total)
    return out
