"""The networks of a training step as one module: DepthNet and MotionNet (or the plain PoseNet).

:class:`DepthMotionSystem` runs DepthNet on the target and both sources as one batch of
``3B`` (the geometric term needs the source depths), and MotionNet on both pairs as one batch of
``2B``; it returns what :class:`asanet.losses.Objective` takes. Which parts run, and which run
without gradient, follows the phase (docs/method.md, training):

========= ======================================== =========================================
phase     trains                                   runs without gradient / skips
========= ======================================== =========================================
1         DepthNet, ASANet encoder, ego-motion dec. motion-field decoder skipped
2         motion-field decoder                     DepthNet, encoder, ego-motion decoder
3         everything                               —
========= ======================================== =========================================

This is the module that :class:`torch.nn.parallel.DistributedDataParallel` wraps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch
from torch import nn

from ..geometry import invert_pose, pose_vector_to_matrix
from .depth import DepthNet
from .motion import FIELD_ROLES, POSE_OUTPUT_SCALE, MotionNet, PoseNet

#: The precisions :class:`DepthMotionSystem` runs in (a configuration's ``"auto"`` resolves to one).
NETWORK_PRECISIONS = ("float32", "bfloat16")

#: The trainable parts, by name, and the modules each phase trains.
PHASE_MODULES = {
    1: ("depth_net", "motion_encoder", "ego_motion_decoder"),
    2: ("motion_field_decoder",),
    3: ("depth_net", "motion_encoder", "ego_motion_decoder", "motion_field_decoder"),
}


@dataclass
class NetworkOutputs:
    """Per-frame network outputs of one batch, laid out as the objective takes them.

    Attributes:
        target_disparities: 4 ``(B, 1, H/2^s, W/2^s)`` disparities of ``I_t``.
        source_disparities: per source (prev, next), 4 disparities; None without geometric term.
        src_T_tgt: per source, ``(B, 4, 4)`` ego-motion target camera -> source camera.
        pose_vectors: per pair, the ``(B, 6)`` vector MotionNet predicted (before the inversion of
            the first pair in temporal order).
        motion_residuals: per source, 4 motion-field residuals ``(B, 6, h, w)`` on the target's
            pixels (the decoder's role that puts the target where this pair has it); None in
            phase 1.
        attention_maps: with ``with_attention``, per source, MotionNet's attention of every ASA
            block ``(B, 2, h, w)`` (channel 0 ``M_S``, 1 ``M_D``; shallowest first); else None.
    """

    target_disparities: list
    source_disparities: Optional[list]
    src_T_tgt: list
    pose_vectors: list
    motion_residuals: Optional[list]
    attention_maps: Optional[list] = None


def has_native_bfloat16(device: torch.device) -> bool:
    """Whether ``device`` runs bfloat16 convolutions natively: a CUDA GPU that supports bfloat16,
    or a CPU with AMX or AVX-512 BF16 instructions (oneDNN's fast bfloat16 kernels; on other
    CPUs bfloat16 is emulated and no faster than float32)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")  # torch.cpu's, private
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


def resolve_precision(precision: str, device: torch.device) -> str:
    """The networks' precision for ``model.precision`` on ``device``: ``"auto"`` is
    ``"bfloat16"`` where :func:`has_native_bfloat16`, else ``"float32"``; the others as given.

    Example:
        >>> resolve_precision("float32", torch.device("cpu"))
        'float32'
    """
    if precision == "auto":
        return "bfloat16" if has_native_bfloat16(device) else "float32"
    return precision


class DepthMotionSystem(nn.Module):
    """DepthNet + MotionNet (``pose_network="asanet"``) or + PoseNet (``"resnet"``).

    Args:
        num_layers: ResNet depth of both encoders.
        pose_network: ``"asanet"`` or ``"resnet"``.
        pair_order: ``"temporal"`` or ``"target_first"`` (see :class:`~asanet.train.config.ModelConfig`).
        field_kind: the motion field's residual, ``"se3"`` or ``"translation"``
            (:class:`~asanet.networks.MotionFieldDecoder`).
        field_translation_scale: metres per unit of the field's raw translation output.
        channels_last: feed the networks channels-last images (and keep their weights so).
        precision: ``"float32"``, or ``"bfloat16"``: the networks run under
            ``torch.autocast(bfloat16)`` (mixed precision; the weights stay float32) and their
            outputs come back as float32, as the objective and the pose algebra take them.

    Shapes:
        forward: ``target, previous, following (B, 3, H, W)`` (the augmented frames the
        networks see), ``phase``, ``with_source_depth`` -> :class:`NetworkOutputs`.
    """

    def __init__(
        self,
        num_layers: int = 18,
        pose_network: str = "asanet",
        pair_order: str = "temporal",
        channels_last: bool = True,
        precision: str = "float32",
        field_kind: str = "se3",
        field_translation_scale: float = POSE_OUTPUT_SCALE,
    ) -> None:
        super().__init__()
        if precision not in NETWORK_PRECISIONS:
            raise ValueError(f"precision must be one of {NETWORK_PRECISIONS}, got {precision!r}")
        if pose_network not in ("asanet", "resnet"):
            raise ValueError(f"pose_network must be 'asanet' or 'resnet', got {pose_network!r}")
        if pair_order not in ("temporal", "target_first"):
            raise ValueError(f"pair_order must be 'temporal' or 'target_first', got {pair_order!r}")
        self.pose_network = pose_network
        self.pair_order = pair_order
        self.channels_last = bool(channels_last)
        self.precision = precision
        self.depth_net = DepthNet(num_layers)
        self.motion_net = (MotionNet(num_layers, field_kind, field_translation_scale) if pose_network == "asanet"
                           else PoseNet(num_layers))
        if self.channels_last:
            self.to(memory_format=torch.channels_last)

    @classmethod
    def from_config(cls, model_config, precision: Optional[str] = None) -> "DepthMotionSystem":
        """The networks that a :class:`~asanet.train.config.ModelConfig` describes, at their initialisation.

        Args:
            model_config: any object with the ``ModelConfig`` fields ``num_layers``,
                ``pose_network``, ``pair_order``, ``motion_field``, ``motion_field_translation_scale``,
                ``channels_last`` and ``precision``.
            precision: overrides ``model_config.precision`` (whose ``"auto"`` must be resolved
                first, :func:`resolve_precision`): inference passes ``"float32"`` whatever
                precision the networks were trained in, so that its outputs are exact.

        Example:
            >>> from asanet.train import load_config
            >>> system = DepthMotionSystem.from_config(load_config("small").model, precision="float32")
            >>> system.pose_network
            'asanet'
        """
        return cls(
            num_layers=model_config.num_layers,
            pose_network=model_config.pose_network,
            pair_order=model_config.pair_order,
            channels_last=model_config.channels_last,
            precision=model_config.precision if precision is None else precision,
            field_kind=model_config.motion_field,
            field_translation_scale=model_config.motion_field_translation_scale,
        )

    def parts(self) -> dict[str, nn.Module]:
        """The trainable parts by the names of :data:`PHASE_MODULES`."""
        parts = {
            "depth_net": self.depth_net,
            "motion_encoder": self.motion_net.encoder,
            "ego_motion_decoder": self.motion_net.ego_motion_decoder,
        }
        if isinstance(self.motion_net, MotionNet):
            parts["motion_field_decoder"] = self.motion_net.motion_field_decoder
        return parts

    def configure_phase(self, phase: int) -> None:
        """Trains the phase's parts; freezes the others (``requires_grad=False`` and ``eval()``,
        so that their BatchNorm statistics stay fixed)."""
        if phase not in PHASE_MODULES:
            raise ValueError(f"phase must be 1, 2 or 3, got {phase!r}")
        if phase != 1 and self.pose_network != "asanet":
            raise ValueError(f"phase {phase} needs the motion field: pose_network must be 'asanet'")
        trained = PHASE_MODULES[phase]
        for name, part in self.parts().items():
            part.train(name in trained)
            part.requires_grad_(name in trained)

    def _format(self, images: torch.Tensor) -> torch.Tensor:
        return images.contiguous(memory_format=torch.channels_last) if self.channels_last else images

    def _networks_precision(self, device: torch.device) -> torch.autocast:
        """The autocast context the networks run in (a no-op for float32)."""
        return torch.autocast(device.type, dtype=torch.bfloat16, enabled=self.precision == "bfloat16")

    def forward(
        self,
        target: torch.Tensor,
        previous: torch.Tensor,
        following: torch.Tensor,
        phase: int,
        with_source_depth: bool = True,
        with_attention: bool = False,
    ) -> NetworkOutputs:
        batch = target.shape[0]
        # DepthNet, the encoder and the ego-motion decoder train in phases 1 and 3 only.
        rigid_trains = phase in (1, 3) and torch.is_grad_enabled()
        with torch.set_grad_enabled(rigid_trains), self._networks_precision(target.device):
            frames = torch.cat([target, previous, following]) if with_source_depth else target
            disparities = self.depth_net(self._format(frames))
        disparities = [_from_bfloat16(d) for d in disparities]
        target_disparities = [d[:batch] for d in disparities]
        source_disparities = None
        if with_source_depth:
            source_disparities = [[d[batch : 2 * batch] for d in disparities], [d[2 * batch :] for d in disparities]]
        pose_vector, dynamic_features, attention = self._ego_motion(
            target, previous, following, rigid_trains, with_attention
        )
        matrices = pose_vector_to_matrix(pose_vector)
        previous_T_target = matrices[:batch]
        if self.pair_order == "temporal":  # the first pair predicted t_T_{t-1}; the warp takes {t-1}_T_t
            previous_T_target = invert_pose(previous_T_target)
        residuals = None
        if phase in (2, 3):
            with self._networks_precision(target.device):
                per_role = self.motion_net.motion_field_decoder(dynamic_features)
            residuals = [
                [_from_bfloat16(r[pair * batch : (pair + 1) * batch]) for r in per_role[role]]
                for pair, role in enumerate(self.field_roles())
            ]
        return NetworkOutputs(
            target_disparities=target_disparities,
            source_disparities=source_disparities,
            src_T_tgt=[previous_T_target, matrices[batch:]],
            pose_vectors=[pose_vector[:batch], pose_vector[batch:]],
            motion_residuals=residuals,
            attention_maps=attention,
        )

    def field_roles(self) -> tuple[int, int]:
        """The decoder role (index into :data:`~asanet.networks.FIELD_ROLES`) of the previous and
        the next pair: the one whose field lives on the target's pixels and maps them into the
        pair's source. In temporal order the target is the second frame of ``(I_{t-1}, I_t)``
        and the first of ``(I_t, I_{t+1})``; stacked target first, it is always the first."""
        first, second = FIELD_ROLES.index("first_is_target"), FIELD_ROLES.index("second_is_target")
        return (second, first) if self.pair_order == "temporal" else (first, first)

    def _ego_motion(self, target, previous, following, trains: bool, with_attention: bool):
        """MotionNet's encoder and ego-motion decoder on both pairs as one batch of ``2B``.

        Returns the ``(2B, 6)`` pose vectors (previous pair first), the dynamic features (None
        for the PoseNet) and, with ``with_attention``, per pair the attention maps of every ASA
        block ``(B, 2, h, w)``.
        """
        batch = target.shape[0]
        if self.pair_order == "temporal":  # both pairs are forward motions: (earlier, later)
            first, second = torch.cat([previous, target]), torch.cat([target, following])
        else:
            first, second = torch.cat([target, target]), torch.cat([previous, following])
        pair = self._format(torch.cat([first, second], dim=1))
        motion_net, attention = self.motion_net, None
        with torch.set_grad_enabled(trains), self._networks_precision(target.device):
            if isinstance(motion_net, MotionNet):
                encoded = motion_net.encoder(pair, return_attention=with_attention)
                static_features, dynamic_features = encoded[0], encoded[1]
                if with_attention:
                    maps = [_from_bfloat16(m) for m in encoded[2]]
                    attention = [[m[:batch] for m in maps], [m[batch:] for m in maps]]
            else:
                static_features, dynamic_features = motion_net.encoder(pair), None
            pose_vector = motion_net.ego_motion_decoder(static_features[-1])
        return _from_bfloat16(pose_vector), dynamic_features, attention


def _from_bfloat16(tensor: torch.Tensor) -> torch.Tensor:
    """A network output of mixed precision as float32; any other dtype (float32, a float64 test
    run) as it is."""
    return tensor.float() if tensor.dtype == torch.bfloat16 else tensor


def run_networks(
    model,
    batch: dict,
    phase: int,
    with_source_depth: bool = True,
    augmented: bool = True,
    with_attention: bool = False,
) -> NetworkOutputs:
    """The networks (a :class:`DepthMotionSystem`, or DDP around one) on a batch of snippets.

    ``augmented`` feeds the colour-jittered frames (``*_aug``, training) instead of the plain ones;
    ``with_attention`` also returns MotionNet's ASA attention maps.
    """
    suffix = "_aug" if augmented else ""
    return model(
        batch[f"image{suffix}"],
        batch[f"image_prev{suffix}"],
        batch[f"image_next{suffix}"],
        phase,
        with_source_depth=with_source_depth,
        with_attention=with_attention,
    )


__all__ = ["DepthMotionSystem", "NetworkOutputs", "PHASE_MODULES", "run_networks"]
