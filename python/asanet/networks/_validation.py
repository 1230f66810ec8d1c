"""The networks' own input rules, on top of the package's checks in :mod:`asanet._validation`.

The encoders downsample five times by 2, so images must have a height and a width that are
multiples of 32.
"""

from __future__ import annotations

import torch

from .._validation import check_same_device_and_dtype, check_tensor, describe

#: Total downsampling of the ResNet encoders (stem stride 2, max-pool 2, layers 2-4 stride 2).
ENCODER_STRIDE = 32

SUPPORTED_NUM_LAYERS = (18, 50)


def check_num_layers(num_layers: object) -> int:
    """Checks that ``num_layers`` names a supported ResNet depth (18 or 50)."""
    if isinstance(num_layers, bool) or num_layers not in SUPPORTED_NUM_LAYERS:
        raise ValueError(f"num_layers must be one of {SUPPORTED_NUM_LAYERS}, got {num_layers!r}")
    return int(num_layers)


#: Smallest image side the U-Net decoders take: their reflection padding needs 2 pixels at 1/32.
DECODER_MIN_SIZE = 2 * ENCODER_STRIDE


def check_images(name: str, images: object, channels: int, min_size: int = ENCODER_STRIDE) -> torch.Tensor:
    """Checks ``images`` is a float ``(B, channels, H, W)`` tensor, ``H, W`` multiples of 32, ``>= min_size``."""
    check_tensor(name, images)
    if images.dim() != 4:
        raise ValueError(f"{name} must have shape (B, {channels}, H, W), got {describe(images)}")
    batch, got_channels, height, width = images.shape
    if got_channels != channels:
        raise ValueError(
            f"{name} must have {channels} channels, shape (B, {channels}, H, W), got {describe(images)}"
        )
    if batch == 0:
        raise ValueError(f"{name} must not be empty, got {describe(images)}")
    if height % ENCODER_STRIDE or width % ENCODER_STRIDE or height == 0 or width == 0:
        raise ValueError(
            f"{name} height and width must be positive multiples of {ENCODER_STRIDE} "
            f"(the encoder's total stride), got H={height}, W={width}"
        )
    if height < min_size or width < min_size:
        raise ValueError(
            f"{name} height and width must be at least {min_size} (the decoder's reflection padding "
            f"needs 2 pixels at 1/32 resolution), got H={height}, W={width}"
        )
    return images


def check_image_pair(target: object, source: object, min_size: int = ENCODER_STRIDE) -> None:
    """Checks ``target`` and ``source`` are matching ``(B, 3, H, W)`` images (see :func:`check_images`)."""
    check_images("target", target, 3, min_size)
    check_images("source", source, 3, min_size)
    if target.shape != source.shape:
        raise ValueError(
            f"target and source must have the same shape, got target {describe(target)} "
            f"and source {describe(source)}"
        )
    check_same_device_and_dtype([("target", target), ("source", source)])
