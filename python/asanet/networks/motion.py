"""MotionNet: ASANet encoder, ego-motion decoder and motion-field decoder (paper §3.1; docs/method.md, networks).

The pair is stacked target first, ``[I_t, I_s]`` (6 channels), and every pose maps target-camera
points into the source camera (``src_T_tgt``). Pose 6-vectors are ``(rx, ry, rz, tx, ty, tz)``.
"""

from __future__ import annotations

import os
from typing import Sequence, Union

import torch
from torch import nn

from ..geometry._torch_poses import pose_vector_to_matrix
from ._validation import DECODER_MIN_SIZE, check_image_pair
from .asa import ASANetEncoder
from .decoder import MultiScaleDecoder
from .resnet import ResNetEncoder

#: Output scale of both decoders (Monodepth2's pose decoder multiplies by 0.01).
POSE_OUTPUT_SCALE = 0.01


class EgoMotionDecoder(nn.Module):
    """Monodepth2's pose decoder for one pose from the final (static) features.

    1x1 squeeze to 256, ReLU, two 3x3 convs (256) with ReLU, 1x1 to 6, spatial mean, x0.01.

    Shapes:
        forward: ``(B, C, h, w)`` -> ``(B, 6)`` pose vector ``(rx, ry, rz, tx, ty, tz)``.
    """

    def __init__(self, in_channels: int) -> None:
        super().__init__()
        self.squeeze = nn.Conv2d(in_channels, 256, 1)
        self.pose_convs = nn.Sequential(
            nn.Conv2d(256, 256, 3, 1, 1), nn.ReLU(inplace=True),
            nn.Conv2d(256, 256, 3, 1, 1), nn.ReLU(inplace=True),
            nn.Conv2d(256, 6, 1),
        )
        self.relu = nn.ReLU(inplace=True)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        out = self.pose_convs(self.relu(self.squeeze(features)))
        return POSE_OUTPUT_SCALE * out.mean(dim=(2, 3))


#: The two roles a stacked pair ``(I_a, I_b)`` can play for the motion field, in the decoder's
#: output order: the field on ``I_a``'s pixels into ``I_b`` (the first frame is the target), and
#: the field on ``I_b``'s pixels into ``I_a`` (the second frame is the target).
FIELD_ROLES = ("first_is_target", "second_is_target")

#: What a motion-field residual may hold: a full 6-DoF ``ΔT`` per pixel, or a translation only.
FIELD_KINDS = ("se3", "translation")


class MotionFieldDecoder(nn.Module):
    """U-Net over the dynamic features giving a per-pixel pose residual at 4 scales, per role.

    Monodepth2's decoder layout (:class:`MultiScaleDecoder`) with linear outputs scaled by 0.01 like
    the ego-motion, one residual per role of :data:`FIELD_ROLES`: a pair ``(I_a, I_b)`` is the
    next pair of target ``a`` (its field lives on ``I_a``'s pixels) and, in temporal order, the
    previous pair of target ``b`` (its field lives on ``I_b``'s pixels). One output per role keeps
    every field well-posed: no input is asked for two different fields (docs/method.md, networks).
    With ``kind="translation"`` each residual is a translation ``(0, 0, 0, tx, ty, tz)`` (the
    rotation part is zero: a residual translation field, as Li et al. 2020). The output
    convolutions start at zero, so ``ΔT = 0`` and the motion field equals the ego-motion until
    training moves them.

    Args:
        encoder_channels: channels of the 5 encoder features.
        kind: ``"se3"`` (6-DoF residual) or ``"translation"``.
        translation_scale: metres per unit of the raw translation output (the rotation's is
            :data:`POSE_OUTPUT_SCALE`, radians). The ego-motion's 0.01 (Monodepth2) suits a
            camera's per-frame motion learned over many steps; a car's own motion is a residual of
            up to metres per frame that the field learns from a zero start in a short phase 2.

    Shapes:
        forward: 5 dynamic features ``(B, C_k, ...)`` -> per role, a list of 4 residuals
        ``(B, 6, H/2^s, W/2^s)`` (finest first): ``residuals[role][scale]``.
    """

    def __init__(self, encoder_channels: Sequence[int], kind: str = "se3",
                 translation_scale: float = POSE_OUTPUT_SCALE) -> None:
        super().__init__()
        if kind not in FIELD_KINDS:
            raise ValueError(f"kind must be one of {FIELD_KINDS}, got {kind!r}")
        if not translation_scale > 0:
            raise ValueError(f"translation_scale must be positive, got {translation_scale!r}")
        self.kind = kind
        self.translation_scale = float(translation_scale)
        self.channels_per_role = 6 if kind == "se3" else 3
        self.decoder = MultiScaleDecoder(encoder_channels, output_channels=len(FIELD_ROLES) * self.channels_per_role)
        for output_conv in self.decoder.output_convs:
            conv = output_conv[1]
            nn.init.zeros_(conv.weight)
            nn.init.zeros_(conv.bias)

    def _as_residual(self, raw: torch.Tensor) -> torch.Tensor:
        """A role's raw output ``(B, 6 or 3, h, w)`` as a ``(B, 6, h, w)`` residual ``ΔT``."""
        translation = self.translation_scale * raw[:, -3:]
        rotation = POSE_OUTPUT_SCALE * raw[:, :3] if self.kind == "se3" else torch.zeros_like(translation)
        return torch.cat([rotation, translation], dim=1)

    def forward(self, dynamic_features: Sequence[torch.Tensor]) -> list[list[torch.Tensor]]:
        outputs = self.decoder(dynamic_features)
        return [
            [self._as_residual(raw.narrow(1, role * self.channels_per_role, self.channels_per_role)) for raw in outputs]
            for role in range(len(FIELD_ROLES))
        ]


class MotionNet(nn.Module):
    """Ego-motion and motion field of a frame pair (paper §3.1, Fig. 1a).

    ``encoder`` (:class:`ASANetEncoder`, 2 images), ``ego_motion_decoder`` on the final static
    features, ``motion_field_decoder`` on the dynamic features. Turn a residual into per-pixel
    poses with :func:`asanet.networks.motion_field_src_T_tgt`.

    Args:
        num_layers: encoder depth, 18 or 50.
        field_kind: what the motion field's residual holds, ``"se3"`` or ``"translation"``
            (:class:`MotionFieldDecoder`).
        field_translation_scale: metres per unit of the field's raw translation output.

    Shapes:
        forward: ``target, source (B, 3, H, W)`` in ``[0, 1]``, ``H, W`` multiples of 32 and at
        least 64 (32 suffice for ``ego_motion``, which has no U-Net decoder) ->
        ``(src_T_tgt (B, 4, 4), pose_vector (B, 6), residuals)`` with ``residuals`` a list of 4
        ``(B, 6, H/2^s, W/2^s)`` motion-field residuals ``ΔT`` on the target's pixels (finest
        first; the decoder's ``"first_is_target"`` role, the pair being stacked target first).
        ego_motion: the same inputs -> ``(src_T_tgt (B, 4, 4), pose_vector (B, 6))``.
    """

    def __init__(self, num_layers: int = 18, field_kind: str = "se3",
                 field_translation_scale: float = POSE_OUTPUT_SCALE) -> None:
        super().__init__()
        self.encoder = ASANetEncoder(num_layers, num_input_images=2)
        self.ego_motion_decoder = EgoMotionDecoder(self.encoder.num_channels[-1])
        self.motion_field_decoder = MotionFieldDecoder(self.encoder.num_channels, field_kind, field_translation_scale)

    def forward(
        self, target: torch.Tensor, source: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        check_image_pair(target, source, DECODER_MIN_SIZE)
        static_features, dynamic_features = self.encoder(torch.cat([target, source], dim=1))
        pose_vector = self.ego_motion_decoder(static_features[-1])
        residuals = self.motion_field_decoder(dynamic_features)[FIELD_ROLES.index("first_is_target")]
        return pose_vector_to_matrix(pose_vector), pose_vector, residuals

    def ego_motion(self, target: torch.Tensor, source: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The visual-odometry path: encoder and ego-motion decoder only."""
        check_image_pair(target, source)
        static_features, _ = self.encoder(torch.cat([target, source], dim=1))
        pose_vector = self.ego_motion_decoder(static_features[-1])
        return pose_vector_to_matrix(pose_vector), pose_vector

    def attention_maps(self, target: torch.Tensor, source: torch.Tensor) -> list[torch.Tensor]:
        """Per-block attention ``(B, 2, h, w)`` (channel 0 ``M_S``, 1 ``M_D``), for visualisation."""
        check_image_pair(target, source)
        return self.encoder(torch.cat([target, source], dim=1), return_attention=True)[2]

    def load_pretrained(self, path: Union[str, os.PathLike]) -> None:
        """Loads ImageNet weights from a local torchvision ResNet checkpoint into the encoder."""
        self.encoder.load_pretrained(path)


class PoseNet(nn.Module):
    """Monodepth2's separate PoseNet: a plain ResNet encoder over the stacked pair + pose decoder.

    The baseline that ASANet is compared with (``pose_network="resnet"`` in the trainer): the
    same :class:`EgoMotionDecoder` on a :class:`~asanet.networks.ResNetEncoder` with 2 input
    images, no attention, no motion field.

    Args:
        num_layers: encoder depth, 18 or 50.

    Shapes:
        forward / ego_motion: ``target, source (B, 3, H, W)`` in ``[0, 1]``, ``H, W`` multiples
        of 32 -> ``(src_T_tgt (B, 4, 4), pose_vector (B, 6))``.
    """

    def __init__(self, num_layers: int = 18) -> None:
        super().__init__()
        self.encoder = ResNetEncoder(num_layers, num_input_images=2)
        self.ego_motion_decoder = EgoMotionDecoder(self.encoder.num_channels[-1])

    def forward(self, target: torch.Tensor, source: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        check_image_pair(target, source)
        pose_vector = self.ego_motion_decoder(self.encoder(torch.cat([target, source], dim=1))[-1])
        return pose_vector_to_matrix(pose_vector), pose_vector

    def ego_motion(self, target: torch.Tensor, source: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The visual-odometry path (the whole network)."""
        return self(target, source)

    def load_pretrained(self, path: Union[str, os.PathLike]) -> None:
        """Loads ImageNet weights from a local torchvision ResNet checkpoint into the encoder."""
        self.encoder.load_pretrained(path)


class EgoMotionPath(nn.Module):
    """``MotionNet.ego_motion`` as a module's ``forward``, e.g. for ``torch.export``.

    Shapes:
        forward: ``target, source (B, 3, H, W)`` -> ``(src_T_tgt (B, 4, 4), pose_vector (B, 6))``.
    """

    def __init__(self, motion_net: MotionNet) -> None:
        super().__init__()
        self.motion_net = motion_net

    def forward(self, target: torch.Tensor, source: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.motion_net.ego_motion(target, source)
