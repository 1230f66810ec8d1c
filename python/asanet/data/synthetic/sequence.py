"""One synthetic sequence: its street, camera path, intrinsics, poses and frames."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..._validation import check_integer
from .layout import generate_layout
from .noise import NoiseBank
from .renderer import FrameRenderer, RenderedFrame
from .shading import StreetShader
from .trajectory import CameraPath, Wiggle

#: KITTI-like normalised intrinsics (Monodepth2's ``fx/W = 0.58``, ``fy/H = 1.92``, centred).
NORMALISED_FOCAL = (0.58, 1.92)


@dataclass(frozen=True)
class SyntheticConfig:
    """What :func:`~asanet.data.synthetic.write_synthetic_dataset` generates.

    Attributes:
        sequences: number of sequences (``00``, ``01``, ...), each a different street.
        frames: frames per sequence (at least 3, so one snippet exists).
        width, height: image size in pixels (default 640x192, the paper's input size).
        movers: moving cars per sequence, cycling through same-direction, oncoming and crossing.
        seed: everything (streets, textures, motion) is a deterministic function of it.
        supersample: colour rays per pixel along each axis (1 is fastest; textures are
            filtered either way).
    """

    sequences: int = 4
    frames: int = 200
    width: int = 640
    height: int = 192
    movers: int = 4
    seed: int = 0
    supersample: int = 1

    def __post_init__(self) -> None:
        for name, minimum in (("sequences", 1), ("frames", 3), ("width", 16), ("height", 16),
                              ("movers", 0), ("seed", 0), ("supersample", 1)):
            check_integer(f"SyntheticConfig.{name}", getattr(self, name), minimum)


def synthetic_intrinsics(width: int, height: int) -> np.ndarray:
    """``(3, 3)`` float64 intrinsics of the synthetic camera at ``width x height`` (pixel centres
    at integers, docs/conventions.md: ``cx = (W - 1) / 2``)."""
    fx, fy = NORMALISED_FOCAL[0] * width, NORMALISED_FOCAL[1] * height
    return np.array([[fx, 0.0, 0.5 * width - 0.5], [0.0, fy, 0.5 * height - 0.5], [0.0, 0.0, 1.0]])


class SyntheticSequence:
    """Sequence ``index`` of a synthetic dataset; building it is cheap, frames render on demand.

    Attributes:
        K: ``(3, 3)`` intrinsics.
        layout: the street (:class:`~.layout.StreetLayout`).
        path: the camera path (:class:`~.trajectory.CameraPath`).
    """

    def __init__(self, config: SyntheticConfig, index: int) -> None:
        self.config = config
        self.index = int(index)
        rng = np.random.default_rng([config.seed, self.index, 0xA5A])
        street_length = config.frames * 1.3 + 50.0
        self.layout = generate_layout(rng, street_length, config.movers)
        self.path = CameraPath(rng, self.layout.road, config.frames)
        brightness = 1.0 + Wiggle.draw(rng, 0.02, 15.0, 60.0)(np.arange(config.frames))
        self.K = synthetic_intrinsics(config.width, config.height)
        noise = NoiseBank(int(rng.integers(1 << 31)))
        self._renderer = FrameRenderer(
            self.layout, self.path, self.K, config.width, config.height, StreetShader(self.layout, noise),
            brightness, config.supersample,
        )

    def __len__(self) -> int:
        return self.config.frames

    def render(self, frame: int) -> RenderedFrame:
        """Colour, depth and moving-object mask of ``frame`` (0-based)."""
        if not 0 <= frame < len(self):
            raise ValueError(f"frame must be in [0, {len(self) - 1}], got {frame}")
        return self._renderer.render(frame)

    def mover_correspondence(self, target: int, source: int) -> np.ndarray:
        """``(H, W, 2)`` pixel ``(u, v)`` in frame ``source`` of every pixel of frame ``target`` that
        sees a moving car, following the car's and the camera's motion (NaN elsewhere): the
        correspondence a motion field should find (:meth:`FrameRenderer.mover_correspondence`)."""
        for name, frame in (("target", target), ("source", source)):
            if not 0 <= frame < len(self):
                raise ValueError(f"{name} must be a frame in [0, {len(self) - 1}], got {frame}")
        return self._renderer.mover_correspondence(target, source)

    def world_T_camera(self) -> np.ndarray:
        """``(N, 4, 4)`` camera-to-world poses, world = the first camera (KITTI ``poses/NN.txt``)."""
        scene_T_camera = np.tile(np.eye(4), (len(self), 1, 1))
        for frame in range(len(self)):
            pose = self.path.pose(frame)
            scene_T_camera[frame, :3, :3] = pose.rotation
            scene_T_camera[frame, :3, 3] = pose.translation
        world_T_camera = np.linalg.inv(scene_T_camera[0]) @ scene_T_camera
        world_T_camera[0] = np.eye(4)  # exactly, not up to rounding
        return world_T_camera
