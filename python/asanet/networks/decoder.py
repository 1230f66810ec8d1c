"""Monodepth2's U-Net decoder, shared by the DepthNet and the motion-field decoder (docs/method.md, networks).

Five stages from the coarsest features up: ``ConvBlock``, nearest x2 upsampling, concatenation
with the encoder feature of the same resolution (none at full resolution), ``ConvBlock``. The
four finest stages end in a 3x3 output convolution, giving outputs at scales 0..3 (``H/2^s``).
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

#: Decoder channels per stage, finest first (Monodepth2).
DECODER_CHANNELS = (16, 32, 64, 128, 256)

#: Output scales, finest first: scale ``s`` has resolution ``(H / 2^s, W / 2^s)``.
NUM_SCALES = 4


class ReflectionConv3x3(nn.Sequential):
    """Reflection padding of 1, then a 3x3 convolution with bias (Monodepth2's ``Conv3x3``)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(nn.ReflectionPad2d(1), nn.Conv2d(in_channels, out_channels, 3))


class ConvBlock(nn.Sequential):
    """``ReflectionConv3x3`` followed by ELU (Monodepth2's ``ConvBlock``)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(ReflectionConv3x3(in_channels, out_channels), nn.ELU(inplace=True))


class MultiScaleDecoder(nn.Module):
    """U-Net decoder returning raw (pre-activation) outputs at 4 scales, finest first.

    Args:
        encoder_channels: channels of the 5 encoder features at strides 2, 4, 8, 16, 32.
        output_channels: channels of each output map.

    Shapes:
        forward: list of 5 features ``(B, C_k, H/2^(k+1), W/2^(k+1))`` -> list of 4 maps
        ``(B, output_channels, H/2^s, W/2^s)`` for ``s = 0, 1, 2, 3``.
    """

    def __init__(self, encoder_channels: Sequence[int], output_channels: int) -> None:
        super().__init__()
        if len(encoder_channels) != 5:
            raise ValueError(f"encoder_channels must list 5 channel counts, got {list(encoder_channels)}")
        self.encoder_channels = tuple(encoder_channels)
        self.output_channels = output_channels
        # Stage i works at stride 2^i; index 0 of each list is the finest stage.
        self.upconvs_before = nn.ModuleList()
        self.upconvs_after = nn.ModuleList()
        for stage in range(5):
            in_channels = encoder_channels[-1] if stage == 4 else DECODER_CHANNELS[stage + 1]
            self.upconvs_before.append(ConvBlock(in_channels, DECODER_CHANNELS[stage]))
            skip_channels = encoder_channels[stage - 1] if stage > 0 else 0
            self.upconvs_after.append(ConvBlock(DECODER_CHANNELS[stage] + skip_channels, DECODER_CHANNELS[stage]))
        self.output_convs = nn.ModuleList(
            ReflectionConv3x3(DECODER_CHANNELS[scale], output_channels) for scale in range(NUM_SCALES)
        )

    def forward(self, features: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        if len(features) != 5:
            raise ValueError(f"features must hold the 5 encoder feature maps, got {len(features)}")
        outputs: list[torch.Tensor] = []
        x = features[-1]
        for stage in range(4, -1, -1):
            x = self.upconvs_before[stage](x)
            x = F.interpolate(x, scale_factor=2.0, mode="nearest")
            if stage > 0:
                x = torch.cat([x, features[stage - 1]], dim=1)
            x = self.upconvs_after[stage](x)
            if stage < NUM_SCALES:
                outputs.append(self.output_convs[stage](x))
        return outputs[::-1]
