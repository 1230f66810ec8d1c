"""A trained (or untrained) DepthNet + MotionNet for inference: depth of images, ego-motion of
frame pairs, trajectories of sequences.

:func:`load_model` reads the networks of a training checkpoint (``asanet train`` writes
``RUN/checkpoints/last.pt``) together with its configuration: the input size, the depth range
and the pair order. :meth:`InferenceModel.untrained` builds the same networks at their
initialisation, the reference every trained metric is shown against.

Example:
    >>> model = InferenceModel.untrained(size=(160, 64))
    >>> frames = torch.rand(2, 3, 64, 160)
    >>> model.depth(frames).shape
    torch.Size([2, 1, 64, 160])
    >>> model.relative_motion(frames[:1], frames[1:]).shape     # later_T_earlier
    torch.Size([1, 4, 4])
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Iterable, Optional, Sequence, Union

import numpy as np
import torch
import torch.nn.functional as F

from .._validation import check_shape, check_size, check_tensor
from ..geometry import chain_relative_poses, pose_vector_to_matrix
from ..networks.depth import disp_to_depth
from ..networks.motion import MotionNet
from ..networks.packed import PackedEgoMotionPath
from ..networks.system import DepthMotionSystem
from ..train.checkpoint import CheckpointError, checkpoint_path, load_checkpoint
from ..train.config import config_from_dict, load_config

ProgressCallback = Callable[[int, int], None]


class InferenceModel:
    """DepthNet and the ego-motion path of a :class:`~asanet.networks.DepthMotionSystem`, in eval
    mode: a checkpoint's networks (:func:`load_model`) or the same networks untrained
    (:meth:`untrained`), run the same way.

    Args:
        system: the networks (moved to ``device`` and put in eval mode).
        config: the :class:`~asanet.train.TrainConfig` they were trained with.
        source: where they come from (a checkpoint path, or ``"untrained"``), for reports.
        device: where inference runs.

        camera: the camera the networks were trained on, as the training data's
            :meth:`~asanet.data.snippets.SnippetDataset.camera` (``K`` at the network input,
            the original ``image_size``, ``field_of_view_deg``), or None where unknown.

    The ego-motion of an ASANet MotionNet runs as a :class:`~asanet.networks.PackedEgoMotionPath`
    (BatchNorm folded, oneDNN-prepacked weights, none of the computation visual odometry leaves
    unused), built from ``system``'s weights at the first :meth:`relative_motion`; a PoseNet runs
    as it trains. Build a new InferenceModel after changing the weights.

    Attributes:
        size: the network input ``(width, height)`` of the configuration.
        min_depth, max_depth: DepthNet's depth range in metres (``disp_to_depth``).
        camera: as given.
    """

    def __init__(self, system, config, source: str = "untrained", device: Union[str, torch.device] = "cpu",
                 camera: Optional[dict] = None) -> None:
        self.camera = camera
        self.device = torch.device(device)
        self.system = system.to(self.device).eval()
        self.config = config
        self.source = str(source)
        self.size = tuple(int(side) for side in config.data.size)
        self.min_depth = float(config.objective.min_depth)
        self.max_depth = float(config.objective.max_depth)
        self._ego_motion_path: Optional[Callable] = None

    # --- construction ---------------------------------------------------------------------
    @classmethod
    def untrained(cls, config=None, size: Optional[Sequence[int]] = None, seed: int = 0,
                  device: Union[str, torch.device] = "cpu") -> "InferenceModel":
        """The networks of ``config`` (default: the ``small`` preset) at their initialisation.

        The initialisation is the trainer's (``torch.manual_seed(config.seed)`` before the
        networks are built), so it is the untrained state of a run with the same configuration
        and ``seed``.
        """
        if config is None:
            overrides: dict = {"seed": int(seed)}
            if size is not None:
                overrides["data"] = {"size": list(check_size("size", size, minimum=64))}
            config = load_config("small", overrides)
        torch.manual_seed(config.seed)
        # Float32 whatever model.precision says: inference stays exact (as load_model's networks).
        system = DepthMotionSystem.from_config(config.model, precision="float32")
        return cls(system, config, "untrained", device)

    # --- inference ------------------------------------------------------------------------
    def _images(self, images: torch.Tensor, name: str) -> torch.Tensor:
        check_tensor(name, images, (4,), non_empty=True)
        check_shape(name, images, ("B", 3, "H", "W"), "(RGB images in [0, 1])")
        images = images.to(self.device, torch.float32)
        if tuple(images.shape[-2:]) != (self.size[1], self.size[0]):
            images = F.interpolate(images, size=(self.size[1], self.size[0]), mode="bilinear",
                                   align_corners=False, antialias=True)
        return images.contiguous(memory_format=torch.channels_last) if self.system.channels_last else images

    @torch.no_grad()
    def disparity(self, images: torch.Tensor) -> torch.Tensor:
        """DepthNet's finest-scale sigmoid disparity ``(B, 1, h, w)`` at the network size."""
        return self.system.depth_net(self._images(images, "images"))[0].contiguous()

    @torch.no_grad()
    def depth(self, images: torch.Tensor) -> torch.Tensor:
        """Depth in metres (up to the monocular scale) of ``images``.

        Args:
            images: ``(B, 3, H, W)`` RGB in ``[0, 1]``, any size (resized to the network's
                :attr:`size` with antialiasing).

        Returns:
            ``(B, 1, H, W)`` float32 depth on :attr:`device`, at the input size: as in
            Monodepth2's evaluation, the scaled disparity ``1 / depth`` is resized bilinearly to
            the input size and inverted.
        """
        height, width = images.shape[-2:]
        depth = disp_to_depth(self.disparity(images), self.min_depth, self.max_depth)
        if tuple(depth.shape[-2:]) != (height, width):
            disparity = F.interpolate(1.0 / depth, size=(height, width), mode="bilinear", align_corners=False)
            depth = 1.0 / disparity
        return depth

    @torch.no_grad()
    def relative_motion(self, earlier: torch.Tensor, later: torch.Tensor) -> torch.Tensor:
        """``later_T_earlier`` ``(B, 4, 4)`` float64: the camera motion from ``earlier`` to ``later``.

        Points in the earlier camera's frame map to the later one's (docs/conventions.md, poses).
        Both pair orders of the trainer give this from the pair stacked ``(earlier, later)``:
        ``temporal`` predicts the later-from-earlier motion of forward pairs, ``target_first``
        predicts ``source_T_target`` with the earlier frame as target.
        """
        earlier, later = self._images(earlier, "earlier"), self._images(later, "later")
        if earlier.shape != later.shape:
            raise ValueError(f"later: expected the shape of earlier {tuple(earlier.shape)}, got {tuple(later.shape)}")
        _, pose_vector = self.ego_motion_path()(earlier, later)
        return pose_vector_to_matrix(pose_vector.double())

    def ego_motion_path(self) -> Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
        """What :meth:`relative_motion` runs: ``(target, source) -> (src_T_tgt, pose_vector)``.

        For a MotionNet, its :class:`~asanet.networks.PackedEgoMotionPath` (built at the first
        call); for a PoseNet, its ``ego_motion``.
        """
        if self._ego_motion_path is None:
            motion_net = self.system.motion_net
            if isinstance(motion_net, MotionNet):
                self._ego_motion_path = PackedEgoMotionPath(motion_net).to(self.device)
            else:
                self._ego_motion_path = motion_net.ego_motion
        return self._ego_motion_path

    def trajectory(self, frames: Iterable[torch.Tensor], progress: Optional[ProgressCallback] = None,
                   total: Optional[int] = None, batch_size: int = 16) -> np.ndarray:
        """Camera-to-world poses ``w_T_ci`` ``(N, 4, 4)`` of a sequence, chained from consecutive pairs.

        ``w_T_c0`` is the identity; ``w_T_c(i+1) = w_T_ci inv(c(i+1)_T_ci)`` with each motion
        from :meth:`relative_motion` (docs/conventions.md, trajectories). Monocular: the scale
        is the network's own.

        Args:
            frames: ``(3, H, W)`` or ``(1, 3, H, W)`` images in ``[0, 1]``, in order (a list or a
                generator; read once).
            progress: called with ``(pairs done, total pairs)`` when ``total`` frames are known.
            total: the number of frames, for the progress callback.
            batch_size: pairs per network call.
        """
        motions: list[np.ndarray] = []
        pending_earlier: list[torch.Tensor] = []
        pending_later: list[torch.Tensor] = []
        previous = None
        pairs_total = max(0, (total or 0) - 1)

        def flush() -> None:
            if pending_earlier:
                motion = self.relative_motion(torch.cat(pending_earlier), torch.cat(pending_later))
                motions.append(motion.cpu().numpy())
                pending_earlier.clear()
                pending_later.clear()
                if progress is not None and pairs_total:
                    progress(sum(len(m) for m in motions), pairs_total)

        for frame in frames:
            frame = frame if frame.dim() == 4 else frame[None]
            if previous is not None:
                pending_earlier.append(previous)
                pending_later.append(frame)
                if len(pending_earlier) >= batch_size:
                    flush()
            previous = frame
        flush()
        if previous is None:
            raise ValueError("frames: expected at least one frame, got none")
        next_T_current = np.concatenate(motions) if motions else np.zeros((0, 4, 4))
        return chain_relative_poses(next_T_current) if len(next_T_current) else np.eye(4)[None]

    def __repr__(self) -> str:
        return (f"InferenceModel({self.source!r}, pose_network={self.system.pose_network!r}, "
                f"size={self.size[0]}x{self.size[1]}, device={self.device})")


def load_model(checkpoint: Union[str, os.PathLike], device: Union[str, torch.device] = "cpu") -> InferenceModel:
    """The networks of a training checkpoint, ready for inference.

    Args:
        checkpoint: a file written by ``asanet train`` (``RUN/checkpoints/last.pt``), or a run
            folder (its last checkpoint is taken).
        device: where the networks run.

    Raises:
        FileNotFoundError: no checkpoint there.
        CheckpointError (a ValueError): the file is not a readable checkpoint of this version,
            or its networks do not fit its configuration.
    """
    path = Path(checkpoint)
    if path.is_dir():
        path = checkpoint_path(path)
    state = load_checkpoint(path, map_location="cpu", required_keys=("models",))
    try:
        config = config_from_dict(state["config"])
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: its configuration is not valid here: {error}") from error
    # Float32 whatever model.precision the run trained with: evaluation and inference stay exact.
    system = DepthMotionSystem.from_config(config.model, precision="float32")
    models = state["models"]
    if not isinstance(models, dict) or "system" not in models:
        raise CheckpointError(f"{path}: 'models' holds no 'system' entry (not written by asanet train?)")
    try:
        system.load_state_dict(models["system"])
    except RuntimeError as error:
        raise CheckpointError(f"{path}: its networks do not match its configuration: {str(error)[:300]}") from error
    camera = state.get("camera")
    return InferenceModel(system, config, str(path), device, camera=camera if isinstance(camera, dict) else None)


__all__ = ["InferenceModel", "load_model"]
