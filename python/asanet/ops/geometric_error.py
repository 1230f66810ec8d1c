"""``asanet.ops.geometric_error``: the depth inconsistency of paper eq. 5 in one pass
(docs/operators.md, geometric_error)."""

from __future__ import annotations

import torch

from .._validation import check_same_device_and_dtype, check_shape, check_tensor
from . import reference
from ._dispatch import dispatch
from ._fake import empty_gradients


def geometric_error(z: torch.Tensor, interpolated_depth: torch.Tensor) -> torch.Tensor:
    """SC-SfMLearner's geometric consistency error ``|z - D'| / (z + D')`` (paper eq. 5).

    ``z`` is the target depth seen from the source camera (``inverse_warp(...).z``) and ``D'``
    the source depth sampled at the warped coordinates: warping ``(image, source depth)`` as
    parts gives it as the second part of ``warped``; of a 4-channel ``[image, source depth]`` it
    is ``warped[:, 3:4]``, which is read in place (no copy).
    The error lies in ``[0, 1]`` for positive depths.

    Args:
        z: ``(B, 1, H, W)`` depth of the warped target points in the source camera (metres).
        interpolated_depth: ``(B, 1, H, W)`` source depth sampled at ``(u', v')``.

    Returns:
        ``(B, 1, H, W)`` error per pixel, differentiable in both inputs.

    Example:
        >>> z = torch.full((1, 1, 2, 3), 3.0); sampled = torch.full((1, 1, 2, 3), 1.0)
        >>> geometric_error(z, sampled)[0, 0, 0, 0].item()
        0.5
    """
    return dispatch(
        (z, interpolated_depth), lambda: _check_inputs("asanet.geometric_error", z, interpolated_depth),
        native=lambda: torch.ops.asanet.geometric_error(z, interpolated_depth),
        reference=lambda: reference.geometric_error(z, interpolated_depth),
    )


def _check_inputs(op: str, z: torch.Tensor, interpolated_depth: torch.Tensor) -> None:
    """Two ``(B, 1, H, W)`` depth maps of one shape, dtype and device."""
    check_tensor("z", z, (4,), float32_or_float64=True, non_empty=True, op=op)
    check_shape("z", z, (None, 1, None, None), "((B, 1, H, W))", op=op)
    check_tensor("interpolated_depth", interpolated_depth, (4,), float32_or_float64=True, non_empty=True, op=op)
    check_shape("interpolated_depth", interpolated_depth, tuple(z.shape), "(the shape of z)", op=op)
    check_same_device_and_dtype([("z", z), ("interpolated_depth", interpolated_depth)], op)


@torch.library.register_fake("asanet::geometric_error")
def _geometric_error_fake(z, interpolated_depth):
    return z.new_empty(z.shape)


@torch.library.register_fake("asanet::_geometric_error_backward")
def _geometric_error_backward_fake(grad, z, interpolated_depth, output_mask):
    return empty_gradients((z, interpolated_depth), output_mask)

