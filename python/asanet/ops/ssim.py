"""``asanet.ops.ssim``: the per-pixel SSIM map (docs/operators.md, ssim)."""

from __future__ import annotations

import torch

from .._validation import check_min_image_size, check_same_device_and_dtype, check_shape, check_tensor
from . import reference
from ._dispatch import dispatch
from ._fake import empty_gradients


def check_image_pair(op: str, first_name: str, first: torch.Tensor, second_name: str, second: torch.Tensor) -> None:
    """Checks two ``(B, C, H, W)`` images of the same shape, dtype and device, at least 2x2."""
    check_tensor(first_name, first, (4,), float32_or_float64=True, non_empty=True, op=op)
    check_min_image_size(first_name, first, op)
    check_tensor(second_name, second, (4,), float32_or_float64=True, non_empty=True, op=op)
    check_shape(second_name, second, tuple(first.shape), f"(the shape of {first_name})", op=op)
    check_same_device_and_dtype([(first_name, first), (second_name, second)], op)


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Structural similarity per pixel and channel (docs/operators.md, ssim).

    3x3 mean window, reflection padding of 1, ``C1 = 0.01^2``, ``C2 = 0.03^2``, biased variances:
    ``SSIM = (2 mu_x mu_y + C1)(2 sigma_xy + C2) / ((mu_x^2 + mu_y^2 + C1)(sigma_x^2 + sigma_y^2 + C2))``.

    Args:
        x: ``(B, C, H, W)`` image in [0, 1], ``H, W >= 2``.
        y: ``(B, C, H, W)`` image of the same shape.

    Returns:
        ``(B, C, H, W)`` SSIM map (1 where the windows are identical). Differentiable in both.

    Example:
        >>> x = torch.rand(1, 3, 8, 8)
        >>> torch.allclose(ssim(x, x), torch.ones_like(x))
        True
    """
    return dispatch(
        (x, y), lambda: check_image_pair("asanet.ssim", "x", x, "y", y),
        native=lambda: torch.ops.asanet.ssim(x, y), reference=lambda: reference.ssim(x, y),
    )


@torch.library.register_fake("asanet::ssim")
def _ssim_fake(x, y):
    return torch.empty_like(x, memory_format=torch.contiguous_format)


@torch.library.register_fake("asanet::_ssim_backward")
def _ssim_backward_fake(grad, x, y, output_mask):
    return empty_gradients((x, y), output_mask)

