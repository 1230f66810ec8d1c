"""The operators' own input rules, on top of the package's checks in :mod:`asanet._validation`,
and the choice between the native kernel and the pure-PyTorch reference.

The kernels trust inputs that passed these checks.
"""

from __future__ import annotations

import torch

from .._validation import check_same_device_and_dtype, check_shape, check_tensor, describe


def check_float_tensor(name: str, tensor: object, ndims: tuple[int, ...]) -> torch.Tensor:
    """Checks ``tensor`` is a non-empty float32/float64 tensor (the kernels' types) of a rank in ``ndims``."""
    return check_tensor(name, tensor, ndims, float32_or_float64=True, non_empty=True)


def check_min_image_size(name: str, tensor: torch.Tensor) -> None:
    """Bilinear sampling with ``align_corners=True`` and reflection padding need ``H, W >= 2``."""
    height, width = tensor.shape[-2:]
    if height < 2 or width < 2:
        raise ValueError(f"{name} must be at least 2x2 pixels (H, W >= 2), got {describe(tensor)}")


def check_image_pair(first_name: str, first: torch.Tensor, second_name: str, second: torch.Tensor) -> None:
    """Checks two ``(B, C, H, W)`` images of the same shape, dtype and device, at least 2x2."""
    check_float_tensor(first_name, first, (4,))
    check_min_image_size(first_name, first)
    check_float_tensor(second_name, second, (4,))
    check_shape(second_name, second, tuple(first.shape), f"(the shape of {first_name})")
    check_same_device_and_dtype([(first_name, first), (second_name, second)])


def values_checkable() -> bool:
    """Value checks read data, which ``torch.compile`` cannot trace: run them only in eager mode."""
    return not torch.compiler.is_compiling()


def uses_native_kernel(tensor: torch.Tensor) -> bool:
    """The native kernels are CPU kernels; other devices (CUDA) run the pure-PyTorch reference."""
    return tensor.device.type == "cpu"
