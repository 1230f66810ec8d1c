"""DepthNet: ResNet encoder + Monodepth2 decoder, sigmoid disparity at 4 scales (docs/method.md, networks)."""

from __future__ import annotations

import os
from typing import Union

import torch
from torch import nn

from ._validation import DECODER_MIN_SIZE, check_images
from .decoder import MultiScaleDecoder
from .resnet import ResNetEncoder

#: Depth range of the disparity-to-depth map (docs/conventions.md, depth), metres: DepthNet's
#: output range, unrelated to the warp's ``asanet.ops.reference.MIN_SOURCE_Z``.
MIN_DEPTH = 0.1
MAX_DEPTH = 100.0


def disp_to_depth(disparity: torch.Tensor, min_depth: float = MIN_DEPTH, max_depth: float = MAX_DEPTH) -> torch.Tensor:
    """Depth from DepthNet's sigmoid output ``σ``: ``1 / (1/max + (1/min - 1/max) σ)`` (docs/conventions.md, depth).

    Unlike Monodepth2's function of the same name this returns the depth only; the scaled
    disparity is its reciprocal.

    Args:
        disparity: ``(B, 1, H, W)`` (any shape) sigmoid output in ``[0, 1]``.
        min_depth: depth at ``σ = 1``, metres (> 0).
        max_depth: depth at ``σ = 0``, metres (> ``min_depth``).

    Returns:
        Depth (camera z) in ``[min_depth, max_depth]``, same shape as ``disparity``.
    """
    if not 0.0 < min_depth < max_depth:
        raise ValueError(f"need 0 < min_depth < max_depth, got min_depth={min_depth}, max_depth={max_depth}")
    min_disparity = 1.0 / max_depth
    max_disparity = 1.0 / min_depth
    return 1.0 / (min_disparity + (max_disparity - min_disparity) * disparity)


class DepthNet(nn.Module):
    """Monodepth2's depth network: ResNet encoder and U-Net decoder with sigmoid outputs.

    ResNet-18: 14,329,236 parameters (encoder 11,176,512, decoder 3,152,724);
    ResNet-50: 32,522,132.

    Args:
        num_layers: encoder depth, 18 or 50.

    Shapes:
        forward: ``images (B, 3, H, W)`` in ``[0, 1]``, ``H, W`` multiples of 32 and at least 64 -> list of 4
        disparities ``(B, 1, H/2^s, W/2^s)`` in ``(0, 1)``, finest (``s = 0``) first; turn them
        into depth with :func:`disp_to_depth` (after upsampling to the input size for the loss).
    """

    def __init__(self, num_layers: int = 18) -> None:
        super().__init__()
        self.encoder = ResNetEncoder(num_layers, num_input_images=1)
        self.decoder = MultiScaleDecoder(self.encoder.num_channels, output_channels=1)

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        check_images("images", images, 3, DECODER_MIN_SIZE)
        return [torch.sigmoid(raw) for raw in self.decoder(self.encoder(images))]

    def load_pretrained(self, path: Union[str, os.PathLike]) -> None:
        """Loads ImageNet weights from a local torchvision ResNet checkpoint into the encoder."""
        self.encoder.load_pretrained(path)
