"""``asanet.ops.motion_field_pose``: the per-pixel poses of the motion field in one pass
(docs/operators.md, motion_field_pose; paper §3.3)."""

from __future__ import annotations

import torch

from .._validation import check_same_device_and_dtype, check_shape, check_tensor
from . import reference
from ._dispatch import dispatch
from ._fake import empty_gradients


def motion_field_pose(residual: torch.Tensor, src_T_tgt: torch.Tensor) -> torch.Tensor:
    """``T^F(p) = exp(ΔT(p)) · T`` at every pixel: ``R^F = R_Δ R``, ``t^F = R_Δ t + t_Δ``.

    ``ΔT(p) = (r, t_Δ)`` is the motion-field residual of pixel ``p`` (axis-angle ``r`` in radians,
    ``t_Δ`` in metres), ``R_Δ = exp([r]x)`` by Rodrigues' formula (as
    :func:`asanet.geometry.pose_vector_to_matrix`), and ``T = [R | t]`` the ego-motion of the
    image. A zero residual gives ``T`` at every pixel, exactly. Differentiable in both inputs;
    the gradient of ``T`` sums over the pixels.

    Args:
        residual: ``(B, 6, H, W)`` residual ``(rx, ry, rz, tx, ty, tz)`` per pixel, at the
            resolution of the warp (any memory layout).
        src_T_tgt: ``(B, 3, 4)`` or ``(B, 4, 4)`` ego-motion, target camera to source camera.

    Returns:
        ``(B, H, W, 3, 4)`` per-pixel pose, the layout :func:`asanet.ops.inverse_warp` takes.

    Example:
        >>> residual = torch.zeros(1, 6, 2, 3); T = torch.eye(4).unsqueeze(0)
        >>> bool((motion_field_pose(residual, T) == T[:, None, None, :3]).all())
        True
    """
    return dispatch(
        (residual, src_T_tgt), lambda: _check_inputs("asanet.motion_field_pose", residual, src_T_tgt),
        native=lambda: torch.ops.asanet.motion_field_pose(residual, src_T_tgt),
        reference=lambda: reference.motion_field_pose(residual, src_T_tgt[:, :3, :]),
    )


def _check_inputs(op: str, residual: torch.Tensor, src_T_tgt: torch.Tensor) -> None:
    """``residual`` ``(B, 6, H, W)`` and ``src_T_tgt`` ``(B, 3, 4)`` or ``(B, 4, 4)``, one dtype and device."""
    check_tensor("residual", residual, (4,), float32_or_float64=True, non_empty=True, op=op)
    check_shape("residual", residual, (None, 6, None, None), "((B, 6, H, W) rotation vectors, then translations)",
                op=op)
    check_tensor("src_T_tgt", src_T_tgt, (3,), float32_or_float64=True, non_empty=True, op=op)
    rows = 4 if src_T_tgt.shape[1] == 4 else 3
    expected = (residual.shape[0], rows, 4)
    check_shape("src_T_tgt", src_T_tgt, expected, "((B, 3, 4) or (B, 4, 4) of residual's batch)", op=op)
    check_same_device_and_dtype([("residual", residual), ("src_T_tgt", src_T_tgt)], op)


@torch.library.register_fake("asanet::motion_field_pose")
def _motion_field_pose_fake(residual, src_T_tgt):
    batch, _, height, width = residual.shape
    return residual.new_empty((batch, height, width, 3, 4))


@torch.library.register_fake("asanet::_motion_field_pose_backward")
def _motion_field_pose_backward_fake(grad, residual, src_T_tgt, output_mask):
    return empty_gradients((residual, src_T_tgt), output_mask)

