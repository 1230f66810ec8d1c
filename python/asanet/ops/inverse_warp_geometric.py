"""``asanet.ops.inverse_warp_geometric``: the warp of an image and its source depth with the
geometric error of paper eq. 5 in the same pass (docs/operators.md, inverse_warp_geometric)."""

from __future__ import annotations

from typing import Sequence, Union

import torch

from . import reference
from ._dispatch import dispatch
from ._fake import empty_gradients
from .inverse_warp import _check_inputs, _parts, in_form_of, op_pose, part_name, reference_call
from .types import GeometricWarpResult


def inverse_warp_geometric(
    src: Union[torch.Tensor, Sequence[torch.Tensor]],
    depth: torch.Tensor,
    K: torch.Tensor,
    src_T_tgt: torch.Tensor,
    padding_mode: str = "border",
) -> GeometricWarpResult:
    """:func:`~asanet.ops.inverse_warp` of ``src`` whose last part is the source depth, and the
    geometric error ``|z - D'| / (z + D')`` of paper eq. 5 (SC-SfMLearner's depth inconsistency),
    in one pass.

    The same values and gradients as ``warp = inverse_warp(src, ...)`` followed by
    ``geometric_error(warp.z, D')`` with ``D'`` the sampled source depth (bitwise so on the CPU),
    without writing ``coords``, ``z`` and ``valid``, nor passing ``z`` and ``D'`` through memory
    to a second operator and their gradients back (docs/performance.md).

    Args:
        src: a sequence (list or tuple) of ``(B, C_i, H, W)`` tensors of one ``B, H, W`` as
            :func:`~asanet.ops.inverse_warp` takes, whose last part is the ``(B, 1, H, W)`` depth
            of the source view, e.g. ``(image, source_depth)``; or that depth alone as a tensor.
        depth, K, src_T_tgt, padding_mode: as :func:`~asanet.ops.inverse_warp`.

    Returns:
        :class:`~asanet.ops.types.GeometricWarpResult` ``(warped, geometric_error (B,1,H,W))``;
        ``warped`` as :func:`~asanet.ops.inverse_warp` gives it, its last part ``D'``. Gradients
        flow to ``src``, ``depth`` and ``src_T_tgt`` from both.

    Example:
        >>> image = torch.rand(1, 3, 4, 6); depth = torch.full((1, 1, 4, 6), 5.0)
        >>> K = torch.tensor([[5.0, 0, 2.5], [0, 5.0, 1.5], [0, 0, 1]])
        >>> (warped, sampled_depth), error = inverse_warp_geometric((image, depth), depth, K, torch.eye(4)[None])
        >>> torch.allclose(warped, image), float(error.abs().max())
        (True, 0.0)
    """
    op = "asanet.inverse_warp_geometric"
    parts = _parts(op, src)
    return dispatch(
        (*parts, depth, K, src_T_tgt), lambda: _check_geometric_inputs(op, parts, depth, K, src_T_tgt, padding_mode),
        native=lambda: _native_inverse_warp_geometric(src, parts, depth, K, src_T_tgt, padding_mode),
        reference=lambda: _reference_inverse_warp_geometric(op, src, parts, depth, K, src_T_tgt, padding_mode),
    )


def _native_inverse_warp_geometric(src, parts: list, depth, K, src_T_tgt, padding_mode: str) -> GeometricWarpResult:
    """The CPU op on checked or yet unchecked inputs (see :func:`._dispatch.dispatch`)."""
    warped, error = torch.ops.asanet.inverse_warp_geometric(parts, depth, K.detach(), op_pose(src_T_tgt), padding_mode)
    return GeometricWarpResult(in_form_of(src, warped), error)


def _reference_inverse_warp_geometric(op: str, src, parts: list, depth, K, src_T_tgt,
                                      padding_mode: str) -> GeometricWarpResult:
    """The pure-PyTorch composite on checked inputs, with the value checks the CPU op makes."""
    return reference_call(reference.inverse_warp_geometric, op, src, parts, depth, K, src_T_tgt, padding_mode)


def _check_geometric_inputs(op: str, parts: list, depth, K, src_T_tgt, padding_mode: str) -> None:
    """:func:`inverse_warp`'s checks, then the last part: the source depth, one channel (the
    order of the CPU op's checks, csrc/ops/cpu/inverse_warp.cpp)."""
    last = parts[-1]
    if isinstance(last, torch.Tensor) and last.dim() == 4 and last.shape[1] != 1:
        raise ValueError(f"{op}: the last part of src, {part_name(len(parts), len(parts) - 1)}, must be the "
                         f"source depth (B, 1, H, W), got {list(last.shape)}")
    _check_inputs(op, parts, depth, K, src_T_tgt, padding_mode)


@torch.library.register_fake("asanet::inverse_warp_geometric")
def _inverse_warp_geometric_fake(src, depth, K, src_T_tgt, padding_mode):
    batch, _, height, width = src[0].shape
    return (
        [torch.empty_like(part, memory_format=torch.contiguous_format) for part in src],
        depth.new_empty((batch, 1, height, width)),
    )


@torch.library.register_fake("asanet::_inverse_warp_geometric_backward")
def _inverse_warp_geometric_backward_fake(grad_warped, grad_geometric_error, sampled_depth, src, depth, K, src_T_tgt,
                                          padding_mode, output_mask):
    grad_src = empty_gradients(src, output_mask[: len(src)])
    grad_depth, grad_pose = empty_gradients((depth, src_T_tgt), output_mask[len(src):])
    return list(grad_src), grad_depth, grad_pose
