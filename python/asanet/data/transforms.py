"""Intrinsics under resizing and flipping, and the snippet augmentation of docs/method.md, training.

Augmentation follows Monodepth2: with probability 0.5 a colour jitter (brightness, contrast,
saturation factors in [0.8, 1.2], hue shift in [-0.1, 0.1] of a turn, applied in a random order)
drawn *once per snippet* and applied to every frame; it produces the ``*_aug`` images that feed
the networks, while the losses keep the un-augmented ones (docs/conventions.md, images). With probability 0.5 the
whole snippet is flipped horizontally: every image and ground-truth map, ``K``
(``cx' = W - 1 - cx``) and the ground-truth relative poses (mirrored: ``F T F`` with
``F = diag(-1, 1, 1)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from .._validation import check_real, check_shape, check_size, check_tensor, is_torch_tensor

#: Sample keys holding ``(C, H, W)`` maps that flip with the images.
IMAGE_KEYS = ("image_prev", "image", "image_next")
AUGMENTED_KEYS = tuple(f"{key}_aug" for key in IMAGE_KEYS)
MAP_KEYS = IMAGE_KEYS + AUGMENTED_KEYS + ("depth_gt", "dynamic_mask_gt")
POSE_KEYS = ("prev_T_tgt", "next_T_tgt")


def scale_intrinsics(K: np.ndarray, from_size: tuple[int, int], to_size: tuple[int, int]) -> np.ndarray:
    """Intrinsics after resizing an image from ``from_size`` to ``to_size`` (docs/conventions.md, intrinsics).

    Pixel centres sit at integer coordinates, so a resize by ``s = W / W0`` maps ``u`` to
    ``(u + 0.5) s - 0.5``: ``fx' = fx s``, ``skew' = skew s``, ``cx' = (cx + 0.5) s - 0.5``, and
    the same along y with ``H / H0``.

    Args:
        K: ``(3, 3)`` intrinsics of the original image, pixels.
        from_size: ``(W0, H0)`` original image size, pixels.
        to_size: ``(W, H)`` resized image size, pixels.

    Returns:
        ``(3, 3)`` float64 intrinsics of the resized image (a new array).
    """
    K = np.array(K, dtype=np.float64, copy=True)
    check_shape("K", K, (3, 3))
    from_width, from_height = check_size("from_size", from_size)
    to_width, to_height = check_size("to_size", to_size)
    scale_x, scale_y = to_width / from_width, to_height / from_height
    K[0, 0] *= scale_x
    K[0, 1] *= scale_x
    K[0, 2] = (K[0, 2] + 0.5) * scale_x - 0.5
    K[1, 1] *= scale_y
    K[1, 2] = (K[1, 2] + 0.5) * scale_y - 0.5
    return K


def flip_intrinsics(K, width: int):
    """Intrinsics of the horizontally flipped image: ``cx' = W - 1 - cx`` (docs/conventions.md, intrinsics).

    Args:
        K: ``(..., 3, 3)`` intrinsics, numpy array or torch tensor.
        width: ``W``, the image width in pixels.

    Returns:
        A copy of ``K`` of the same type, dtype and shape, with ``cx`` mirrored.
    """
    flipped = K.clone() if isinstance(K, torch.Tensor) else np.array(K, copy=True)
    check_shape("K", flipped, (..., 3, 3))
    if isinstance(width, bool) or not float(width).is_integer() or width <= 0:
        raise ValueError(f"width must be a positive whole number of pixels, got {width!r}")
    flipped[..., 0, 2] = width - 1 - flipped[..., 0, 2]
    return flipped


def flip_pose(a_T_b: torch.Tensor) -> torch.Tensor:
    """The rigid motion seen in mirrored images: ``F a_T_b F`` with ``F = diag(-1, 1, 1, 1)``.

    Mirroring ``x`` negates the rotation's off-diagonal entries of the first row and column and
    the translation's ``x``; the result is again a rotation (``det`` stays ``+1``).

    Args:
        a_T_b: ``(..., 4, 4)`` rigid transforms.

    Returns:
        ``(..., 4, 4)`` mirrored transforms, same dtype and device.
    """
    if not is_torch_tensor(a_T_b):
        raise TypeError(f"a_T_b must be a torch.Tensor, got {type(a_T_b).__name__}")
    check_shape("a_T_b", a_T_b, (..., 4, 4))
    mirror = torch.ones(4, dtype=a_T_b.dtype, device=a_T_b.device)
    mirror[0] = -1.0
    return a_T_b * mirror[:, None] * mirror[None, :]


# -- colour ------------------------------------------------------------------------------------


def _check_rgb(image: object) -> None:
    """Checks ``image`` is a floating-point ``(..., 3, H, W)`` tensor."""
    check_tensor("image", image)
    check_shape("image", image, (..., 3, "H", "W"), "(RGB)")


def _check_factor(factor: float) -> None:
    check_real("factor", factor, 0)


def _grayscale(image: torch.Tensor) -> torch.Tensor:
    """ITU-R 601 luma ``(..., 1, H, W)`` of RGB ``(..., 3, H, W)``."""
    weights = torch.tensor([0.299, 0.587, 0.114], dtype=image.dtype, device=image.device)
    return (image * weights[:, None, None]).sum(-3, keepdim=True)


def adjust_brightness(image: torch.Tensor, factor: float) -> torch.Tensor:
    """Scales the intensities, ``clamp(factor * x, 0, 1)`` (as torchvision).

    Args:
        image: ``(..., 3, H, W)`` RGB in ``[0, 1]``.
        factor: ``>= 0``; 1 keeps the image, 0 makes it black.

    Returns:
        ``(..., 3, H, W)`` in ``[0, 1]``, same dtype and device.
    """
    _check_rgb(image)
    _check_factor(factor)
    return (image * factor).clamp(0.0, 1.0)


def adjust_contrast(image: torch.Tensor, factor: float) -> torch.Tensor:
    """Blend with the mean luma of each image (as torchvision); ``image`` ``(..., 3, H, W)``."""
    _check_rgb(image)
    _check_factor(factor)
    mean = _grayscale(image).mean(dim=(-3, -2, -1), keepdim=True)
    return (factor * image + (1.0 - factor) * mean).clamp(0.0, 1.0)


def adjust_saturation(image: torch.Tensor, factor: float) -> torch.Tensor:
    """Blends each pixel with its luma, ``clamp(f x + (1 - f) Y(x), 0, 1)`` (as torchvision).

    ``Y = 0.299 R + 0.587 G + 0.114 B`` (ITU-R 601).

    Args:
        image: ``(..., 3, H, W)`` RGB in ``[0, 1]``.
        factor: ``>= 0``; 1 keeps the image, 0 gives its grey version, above 1 saturates.

    Returns:
        ``(..., 3, H, W)`` in ``[0, 1]``, same dtype and device.
    """
    _check_rgb(image)
    _check_factor(factor)
    return (factor * image + (1.0 - factor) * _grayscale(image)).clamp(0.0, 1.0)


def adjust_hue(image: torch.Tensor, shift: float) -> torch.Tensor:
    """Rotates the hue by ``shift`` turns (in [-0.5, 0.5]) in HSV space, as torchvision.

    ``image`` is ``(..., 3, H, W)`` RGB in ``[0, 1]``; the result has the same shape.
    """
    _check_rgb(image)
    red, green, blue = image.unbind(-3)
    maximum, _ = image.max(-3)
    minimum, _ = image.min(-3)
    chroma = maximum - minimum
    safe_chroma = torch.where(chroma > 0, chroma, torch.ones_like(chroma))
    hue_red = ((green - blue) / safe_chroma) % 6.0
    hue_green = (blue - red) / safe_chroma + 2.0
    hue_blue = (red - green) / safe_chroma + 4.0
    hue = torch.where(maximum == red, hue_red, torch.where(maximum == green, hue_green, hue_blue))
    hue = torch.where(chroma > 0, hue / 6.0, torch.zeros_like(hue))
    hue = (hue + shift) % 1.0
    saturation = torch.where(maximum > 0, chroma / torch.where(maximum > 0, maximum, torch.ones_like(maximum)),
                             torch.zeros_like(maximum))
    value = maximum
    # HSV -> RGB: channel n takes v - v s max(0, min(k, 4 - k, 1)), k = (n + 6 h) mod 6.
    channels = []
    for offset in (5.0, 3.0, 1.0):
        k = (offset + hue * 6.0) % 6.0
        channels.append(value - value * saturation * torch.clamp(torch.minimum(k, 4.0 - k), 0.0, 1.0))
    return torch.stack(channels, -3).clamp(0.0, 1.0)


@dataclass(frozen=True)
class ColourJitter:
    """One colour-jitter draw: factors, hue shift and the order of the four adjustments."""

    brightness: float
    contrast: float
    saturation: float
    hue: float
    order: tuple[int, ...]

    def __call__(self, image: torch.Tensor) -> torch.Tensor:
        operations = (
            lambda x: adjust_brightness(x, self.brightness),
            lambda x: adjust_contrast(x, self.contrast),
            lambda x: adjust_saturation(x, self.saturation),
            lambda x: adjust_hue(x, self.hue),
        )
        for index in self.order:
            image = operations[index](image)
        return image


@dataclass(frozen=True)
class SnippetAugmentation:
    """The augmentation of docs/method.md, training, of a sample dict (see the module docstring).

    Args:
        jitter_probability: probability of colour jitter for a snippet.
        flip_probability: probability of a horizontal flip of a snippet.
        brightness, contrast, saturation: factors drawn from ``[1 - x, 1 + x]``.
        hue: shift drawn from ``[-hue, hue]`` (turns).
    """

    jitter_probability: float = 0.5
    flip_probability: float = 0.5
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.1

    def __post_init__(self) -> None:
        for name in ("jitter_probability", "flip_probability"):
            check_real(name, getattr(self, name), 0, 1)
        for name in ("brightness", "contrast", "saturation"):
            check_real(name, getattr(self, name), 0, 1, high_open=True)
        check_real("hue", self.hue, 0, 0.5)

    def draw_jitter(self, generator: Optional[torch.Generator] = None) -> ColourJitter:
        values = torch.rand(4, generator=generator, dtype=torch.float64).tolist()
        order = tuple(torch.randperm(4, generator=generator).tolist())
        return ColourJitter(
            brightness=1.0 + self.brightness * (2.0 * values[0] - 1.0),
            contrast=1.0 + self.contrast * (2.0 * values[1] - 1.0),
            saturation=1.0 + self.saturation * (2.0 * values[2] - 1.0),
            hue=self.hue * (2.0 * values[3] - 1.0),
            order=order,
        )

    def __call__(self, sample: dict, generator: Optional[torch.Generator] = None) -> dict:
        """Augments a sample in place (and returns it); draws use ``generator`` or torch's global RNG."""
        jitter_draw, flip_draw = torch.rand(2, generator=generator, dtype=torch.float64).tolist()
        if jitter_draw < self.jitter_probability:
            jitter = self.draw_jitter(generator)
            for key, augmented in zip(IMAGE_KEYS, AUGMENTED_KEYS):
                sample[augmented] = jitter(sample[key])
        if flip_draw < self.flip_probability:
            width = sample["image"].shape[-1]
            for key in MAP_KEYS:
                if key in sample:
                    sample[key] = sample[key].flip(-1)
            sample["K"] = flip_intrinsics(sample["K"], width)
            for key in POSE_KEYS:
                if key in sample:
                    sample[key] = flip_pose(sample[key])
            sample["flipped"] = torch.tensor(True)
        return sample
