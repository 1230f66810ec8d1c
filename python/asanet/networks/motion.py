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


class MotionFieldDecoder(nn.Module):
    """U-Net over the dynamic features giving a per-pixel pose residual at 4 scales.

    Monodepth2's decoder layout (:class:`MultiScaleDecoder`) with 6 linear output channels scaled
    by 0.01 like the ego-motion. The output convolutions start at zero, so ``ΔT = 0`` and the motion
    field equals the ego-motion until training moves them (docs/method.md, networks).

    Shapes:
        forward: 5 dynamic features -> list of 4 residuals ``(B, 6, H/2^s, W/2^s)``, finest first.
    """

    def __init__(self, encoder_channels: Sequence[int]) -> None:
        super().__init__()
        self.decoder = MultiScaleDecoder(encoder_channels, output_channels=6)
        for output_conv in self.decoder.output_convs:
            conv = output_conv[1]
            nn.init.zeros_(conv.weight)
            nn.init.zeros_(conv.bias)

    def forward(self, dynamic_features: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        return [POSE_OUTPUT_SCALE * raw for raw in self.decoder(dynamic_features)]


class MotionNet(nn.Module):
    """Ego-motion and motion field of a frame pair (paper §3.1, Fig. 1a).

    ``encoder`` (:class:`ASANetEncoder`, 2 images), ``ego_motion_decoder`` on the final static
    features, ``motion_field_decoder`` on the dynamic features. Turn a residual into per-pixel
    poses with :func:`asanet.networks.motion_field_src_T_tgt`.

    Args:
        num_layers: encoder depth, 18 or 50.

    Shapes:
        forward: ``target, source (B, 3, H, W)`` in ``[0, 1]``, ``H, W`` multiples of 32 and at
        least 64 (32 suffice for ``ego_motion``, which has no U-Net decoder) ->
        ``(src_T_tgt (B, 4, 4), pose_vector (B, 6), residuals)`` with ``residuals`` a list of 4
        ``(B, 6, H/2^s, W/2^s)`` motion-field residuals ``ΔT`` (finest first).
        ego_motion: the same inputs -> ``(src_T_tgt (B, 4, 4), pose_vector (B, 6))``.
    """

    def __init__(self, num_layers: int = 18) -> None:
        super().__init__()
        self.encoder = ASANetEncoder(num_layers, num_input_images=2)
        self.ego_motion_decoder = EgoMotionDecoder(self.encoder.num_channels[-1])
        self.motion_field_decoder = MotionFieldDecoder(self.encoder.num_channels)

    def forward(
        self, target: torch.Tensor, source: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        check_image_pair(target, source, DECODER_MIN_SIZE)
        static_features, dynamic_features = self.encoder(torch.cat([target, source], dim=1))
        pose_vector = self.ego_motion_decoder(static_features[-1])
        residuals = self.motion_field_decoder(dynamic_features)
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
