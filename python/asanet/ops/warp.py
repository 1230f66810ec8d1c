"""``asanet.ops.inverse_warp``: fused backproject, transform, project and bilinear sampling."""

from __future__ import annotations

import torch

from . import reference
from ._validation import (
    check_float_tensor,
    check_min_image_size,
    check_same_device_and_dtype,
    check_shape,
    uses_native_kernel,
    values_checkable,
)
from .types import WarpResult

PADDING_MODES = ("border", "zeros")
#: float32 kernels gather taps with int32 indices into an image plane.
MAX_FLOAT32_PIXELS = 2**31 - 1


def inverse_warp(
    src: torch.Tensor,
    depth: torch.Tensor,
    K: torch.Tensor,
    src_T_tgt: torch.Tensor,
    padding_mode: str = "border",
) -> WarpResult:
    """Synthesises the target view from ``src`` (docs/operators.md, inverse_warp; paper eq. 1).

    For each target pixel ``p = (u, v, 1)``: ``X = depth(p) K^-1 p``, ``X' = R(p) X + t(p)``,
    ``z = X'_z``, ``(u', v') = (K X')_xy / max(z, 1e-3)``, and ``src`` is sampled bilinearly at
    ``(u', v')`` with pixel centres at integer coordinates (``align_corners=True``).

    Args:
        src: ``(B, C, H, W)`` source frame (or any stack of per-pixel channels, ``C >= 1``;
            ``[image, source depth]`` as ``C = 4`` warps both in one pass).
        depth: ``(B, 1, H, W)`` depth of the target view (camera z, not ray length).
        K: ``(B, 3, 3)`` or ``(3, 3)`` intrinsics in pixels; a constant (no gradient).
        src_T_tgt: global ``(B, 3, 4)`` / ``(B, 4, 4)`` or per-pixel ``(B, H, W, 3, 4)`` /
            ``(B, H, W, 4, 4)`` pose mapping target-camera points to the source camera.
        padding_mode: ``"border"`` clamps the sampling coordinate into the image (Monodepth2);
            ``"zeros"`` reads taps outside the image as 0 (SC-SfMLearner).

    Returns:
        :class:`~asanet.ops.types.WarpResult` ``(warped (B,C,H,W), coords (B,2,H,W),
        z (B,1,H,W), valid (B,1,H,W))``. Gradients flow to ``src``, ``depth`` and
        ``src_T_tgt`` from ``warped``, ``coords`` and ``z``.

    Example:
        >>> src = torch.rand(1, 3, 4, 6); depth = torch.full((1, 1, 4, 6), 5.0)
        >>> K = torch.tensor([[5.0, 0, 2.5], [0, 5.0, 1.5], [0, 0, 1]])
        >>> identity = torch.eye(4).unsqueeze(0)
        >>> torch.allclose(inverse_warp(src, depth, K, identity).warped, src, atol=1e-6)
        True
    """
    op = "asanet.inverse_warp"
    check_float_tensor(op, "src", src, (4,))
    batch, _, height, width = src.shape
    check_min_image_size(op, "src", src)
    check_float_tensor(op, "depth", depth, (4,))
    check_shape(op, "depth", depth, (batch, 1, height, width), "(B, 1, H, W) like src")
    check_float_tensor(op, "K", K, (2, 3))
    check_shape(op, "K", K, (3, 3) if K.dim() == 2 else (batch, 3, 3), "((3, 3) or (B, 3, 3))")
    check_float_tensor(op, "src_T_tgt", src_T_tgt, (3, 5))
    if src_T_tgt.dim() == 3:
        rows = 4 if src_T_tgt.shape[1] == 4 else 3
        check_shape(op, "src_T_tgt", src_T_tgt, (batch, rows, 4), "(global (B, 3, 4) or (B, 4, 4))")
    else:
        rows = 4 if src_T_tgt.shape[-2] == 4 else 3
        check_shape(op, "src_T_tgt", src_T_tgt, (batch, height, width, rows, 4),
                    "(per-pixel (B, H, W, 3, 4) or (B, H, W, 4, 4))")
    check_same_device_and_dtype(op, [("src", src), ("depth", depth), ("K", K), ("src_T_tgt", src_T_tgt)])
    if padding_mode not in PADDING_MODES:
        raise ValueError(f"{op}: padding_mode must be one of {PADDING_MODES}, got {padding_mode!r}")
    K = K.expand(batch, 3, 3) if K.dim() == 2 else K
    if values_checkable():
        intrinsics = K.detach().double()
        if not bool(torch.isfinite(intrinsics).all()):
            raise ValueError(f"{op}: K must hold finite values (no NaN or infinity)")
        determinant = torch.linalg.det(intrinsics)
        # Also relative to Hadamard's bound (the product of the row lengths): a singular K with
        # large entries has a determinant round-off above 1e-12.
        magnitude, hadamard = determinant.abs(), intrinsics.norm(dim=-1).prod(-1)
        if not bool(((magnitude > 1e-12) & (magnitude > 1e-12 * hadamard)).all()):
            raise ValueError(f"{op}: K must be invertible, got determinant(s) {determinant.tolist()}")
    pose = src_T_tgt[..., :3, :]
    if not uses_native_kernel(src):
        return reference.inverse_warp(src, depth, K, pose, padding_mode)
    if src.dtype == torch.float32 and height * width > MAX_FLOAT32_PIXELS:
        raise ValueError(
            f"{op}: src must have at most {MAX_FLOAT32_PIXELS} pixels (H * W) in float32 (the CPU kernels index "
            f"taps with int32), got {height}x{width}; use float64"
        )
    return WarpResult(*torch.ops.asanet.inverse_warp(src, depth, K.detach(), pose, padding_mode))


@torch.library.register_fake("asanet::inverse_warp")
def _inverse_warp_fake(src, depth, K, src_T_tgt, padding_mode):
    batch, _, height, width = src.shape
    return (
        torch.empty_like(src, memory_format=torch.contiguous_format),
        src.new_empty((batch, 2, height, width)),
        src.new_empty((batch, 1, height, width)),
        src.new_empty((batch, 1, height, width)),
    )


@torch.library.register_fake("asanet::inverse_warp_backward")
def _inverse_warp_backward_fake(grad_warped, grad_coords, grad_z, src, depth, K, src_T_tgt, padding_mode, output_mask):
    # Gradients not asked for by output_mask come back empty, as from the kernel.
    return tuple(
        torch.empty_like(tensor, memory_format=torch.contiguous_format) if needed else tensor.new_empty((0,))
        for tensor, needed in zip((src, depth, src_T_tgt), output_mask)
    )


def _setup_context(ctx, inputs, output):
    src, depth, K, src_T_tgt, padding_mode = inputs
    ctx.save_for_backward(src, depth, K, src_T_tgt)
    ctx.padding_mode = padding_mode
    ctx.mark_non_differentiable(output[3])
    # Outputs the loss does not use (often coords, z) get None instead of a zero-filled tensor.
    ctx.set_materialize_grads(False)


def _backward(ctx, grad_warped, grad_coords, grad_z, _grad_valid):
    src, depth, K, src_T_tgt = ctx.saved_tensors
    output_mask = [ctx.needs_input_grad[0], ctx.needs_input_grad[1], ctx.needs_input_grad[3]]
    unused = src.new_empty((0,))  # the kernel reads an empty gradient as zeros
    grad_src, grad_depth, grad_pose = torch.ops.asanet.inverse_warp_backward(
        unused if grad_warped is None else grad_warped,
        unused if grad_coords is None else grad_coords,
        unused if grad_z is None else grad_z,
        src, depth, K, src_T_tgt, ctx.padding_mode, output_mask,
    )
    return (
        grad_src if output_mask[0] else None,
        grad_depth if output_mask[1] else None,
        None,
        grad_pose if output_mask[2] else None,
        None,
    )


torch.library.register_autograd("asanet::inverse_warp", _backward, setup_context=_setup_context)
