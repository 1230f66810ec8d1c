"""``asanet.ops.inverse_warp``: fused backproject, transform, project and bilinear sampling."""

from __future__ import annotations

from typing import Sequence, Union

import torch

from .._validation import check_min_image_size, check_same_device_and_dtype, check_shape, check_tensor
from . import reference
from ._dispatch import dispatch, values_checkable
from ._fake import empty_gradients
from .types import WarpResult

PADDING_MODES = ("border", "zeros")
#: float32 kernels index taps with int32 into planes padded by 2 pixels before and 3 after each
#: row and column: (H + 5) * (W + 5) values at most.
MAX_FLOAT32_PIXELS = 2**31 - 1
#: The margin of those planes, in pixels along each axis.
TAP_PLANE_MARGIN = 5


def inverse_warp(
    src: Union[torch.Tensor, Sequence[torch.Tensor]],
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
        src: ``(B, C, H, W)`` source frame (or any stack of per-pixel channels, ``C >= 1``), or a
            sequence (list or tuple) of ``(B, C_i, H, W)`` tensors of one ``B, H, W``, e.g.
            ``(image, source_depth)``: sampled together in one pass, without copying them into one
            tensor, and the backward computes the gradient of only the parts that need one.
        depth: ``(B, 1, H, W)`` depth of the target view (camera z, not ray length).
        K: ``(B, 3, 3)`` or ``(3, 3)`` intrinsics in pixels; a constant (no gradient).
        src_T_tgt: global ``(B, 3, 4)`` / ``(B, 4, 4)`` or per-pixel ``(B, H, W, 3, 4)`` /
            ``(B, H, W, 4, 4)`` pose mapping target-camera points to the source camera.
        padding_mode: ``"border"`` clamps the sampling coordinate into the image (Monodepth2);
            ``"zeros"`` reads taps outside the image as 0 (SC-SfMLearner).

    Returns:
        :class:`~asanet.ops.types.WarpResult` ``(warped, coords (B,2,H,W), z (B,1,H,W),
        valid (B,1,H,W))``; ``warped`` is ``(B, C, H, W)`` for a tensor ``src`` and a tuple of
        ``(B, C_i, H, W)``, one per part, for a sequence. Gradients flow to ``src``, ``depth``
        and ``src_T_tgt`` from ``warped``, ``coords`` and ``z``. In messages the parts of a
        sequence are named ``src[i]`` (``src`` when it holds one tensor).

    Example:
        >>> src = torch.rand(1, 3, 4, 6); depth = torch.full((1, 1, 4, 6), 5.0)
        >>> K = torch.tensor([[5.0, 0, 2.5], [0, 5.0, 1.5], [0, 0, 1]])
        >>> identity = torch.eye(4).unsqueeze(0)
        >>> torch.allclose(inverse_warp(src, depth, K, identity).warped, src, atol=1e-6)
        True
        >>> image, sampled_depth = inverse_warp((src, depth), depth, K, identity).warped
        >>> tuple(sampled_depth.shape)
        (1, 1, 4, 6)
    """
    op = "asanet.inverse_warp"
    parts = _parts(op, src)
    return dispatch(
        (*parts, depth, K, src_T_tgt), lambda: _check_inputs(op, parts, depth, K, src_T_tgt, padding_mode),
        native=lambda: _native_inverse_warp(src, parts, depth, K, src_T_tgt, padding_mode),
        reference=lambda: _reference_inverse_warp(op, src, parts, depth, K, src_T_tgt, padding_mode),
    )


def _native_inverse_warp(src, parts: list, depth, K, src_T_tgt, padding_mode: str) -> WarpResult:
    """The CPU op on checked or yet unchecked inputs (see :func:`._dispatch.dispatch`)."""
    warped, coords, z, valid = torch.ops.asanet.inverse_warp(parts, depth, K.detach(), op_pose(src_T_tgt),
                                                             padding_mode)
    return WarpResult(in_form_of(src, warped), coords, z, valid)


def op_pose(src_T_tgt: torch.Tensor) -> torch.Tensor:
    """The pose as the CPU ops take it: a 4x4 pose passes its first three rows, any other shape
    goes to the op as it is, which refuses it."""
    return src_T_tgt[..., :3, :] if src_T_tgt.shape[-2:] == (4, 4) else src_T_tgt


def in_form_of(src, warped: list):
    """The op's list of warped parts as the caller gave ``src``: a tensor for a tensor, else a tuple."""
    return warped[0] if isinstance(src, torch.Tensor) else tuple(warped)


def _reference_inverse_warp(op: str, src, parts: list, depth, K, src_T_tgt, padding_mode: str) -> WarpResult:
    """The pure-PyTorch composite on checked inputs, with the value checks the CPU op makes."""
    return reference_call(reference.inverse_warp, op, src, parts, depth, K, src_T_tgt, padding_mode)


def reference_call(function, op: str, src, parts: list, depth, K, src_T_tgt, padding_mode: str):
    """``function`` (a warp of :mod:`asanet.ops.reference`) on checked inputs, after the value
    checks the CPU op makes, with ``K`` per batch element and the pose's first three rows."""
    if values_checkable():
        _check_intrinsics_values(op, K)
    K = K.expand(parts[0].shape[0], 3, 3) if K.dim() == 2 else K
    return function(src if isinstance(src, torch.Tensor) else tuple(parts), depth, K, src_T_tgt[..., :3, :],
                    padding_mode)


def _check_inputs(op: str, parts: list, depth: torch.Tensor, K: torch.Tensor, src_T_tgt: torch.Tensor,
                  padding_mode: str) -> None:
    """The shapes, dtypes and devices of :func:`inverse_warp`'s inputs (docs/operators.md, inverse_warp)."""
    names = [part_name(len(parts), index) for index in range(len(parts))]
    check_tensor(names[0], parts[0], (4,), float32_or_float64=True, non_empty=True, op=op)
    batch, _, height, width = parts[0].shape
    check_min_image_size(names[0], parts[0], op)
    for name, part in zip(names[1:], parts[1:]):
        check_tensor(name, part, (4,), float32_or_float64=True, non_empty=True, op=op)
        check_shape(name, part, (batch, None, height, width), "(B, *, H, W) like src[0]", op=op)
    check_tensor("depth", depth, (4,), float32_or_float64=True, non_empty=True, op=op)
    check_shape("depth", depth, (batch, 1, height, width), "(B, 1, H, W) like src", op=op)
    check_tensor("K", K, (2, 3), float32_or_float64=True, non_empty=True, op=op)
    check_shape("K", K, (3, 3) if K.dim() == 2 else (batch, 3, 3), "((3, 3) or (B, 3, 3))", op=op)
    check_tensor("src_T_tgt", src_T_tgt, (3, 5), float32_or_float64=True, non_empty=True, op=op)
    if src_T_tgt.dim() == 3:
        rows = 4 if src_T_tgt.shape[1] == 4 else 3
        check_shape("src_T_tgt", src_T_tgt, (batch, rows, 4), "(global (B, 3, 4) or (B, 4, 4))", op=op)
    else:
        rows = 4 if src_T_tgt.shape[-2] == 4 else 3
        check_shape("src_T_tgt", src_T_tgt, (batch, height, width, rows, 4),
                    "(per-pixel (B, H, W, 3, 4) or (B, H, W, 4, 4))", op=op)
    check_same_device_and_dtype([*zip(names, parts), ("depth", depth), ("K", K), ("src_T_tgt", src_T_tgt)], op)
    if padding_mode not in PADDING_MODES:
        raise ValueError(f"{op}: padding_mode must be one of {PADDING_MODES}, got {padding_mode!r}")
    if parts[0].device.type == "cpu":
        _check_float32_size(op, parts[0])


def _check_float32_size(op: str, image: torch.Tensor) -> None:
    """float32 images the native kernels can index: see :data:`MAX_FLOAT32_PIXELS`."""
    height, width = image.shape[-2:]
    margin = TAP_PLANE_MARGIN
    if image.dtype == torch.float32 and (height + margin) * (width + margin) > MAX_FLOAT32_PIXELS:
        raise ValueError(
            f"{op}: src must have at most {MAX_FLOAT32_PIXELS} pixels with a {margin}-pixel margin "
            f"((H + {margin}) * (W + {margin})) in float32 (the CPU kernels index taps with int32), got "
            f"{height}x{width}; use float64"
        )


def _check_intrinsics_values(op: str, K: torch.Tensor) -> None:
    """Every ``K`` of the batch finite and invertible (the reference path's check; the CPU op runs
    the same check in C++, with the same messages, ``csrc/ops/common/checks.h``)."""
    intrinsics = K.detach().double()
    if not bool(torch.isfinite(intrinsics).all()):
        raise ValueError(f"{op}: K must hold finite values (no NaN or infinity)")
    determinant = torch.linalg.det(intrinsics)
    # Also relative to Hadamard's bound (the product of the row lengths): a singular K with
    # large entries has a determinant round-off above 1e-12.
    magnitude, hadamard = determinant.abs(), intrinsics.norm(dim=-1).prod(-1)
    if not bool(((magnitude > 1e-12) & (magnitude > 1e-12 * hadamard)).all()):
        raise ValueError(f"{op}: K must be invertible, got determinant(s) {determinant.tolist()}")


def part_name(parts: int, index: int) -> str:
    """The name of part ``index`` of ``src`` in messages (as the C++ op names it): ``src`` when
    ``src`` is one tensor (one part), else ``src[0]``, ``src[1]``, ..."""
    return "src" if parts == 1 else f"src[{index}]"


def _parts(op: str, src: object) -> list:
    """``src`` as a list of parts: ``[src]`` for a tensor (or anything else, which the tensor
    checks then refuse by name), the items of a list or tuple."""
    if not isinstance(src, (list, tuple)):
        return [src]
    if not src:
        raise ValueError(f"{op}: src must be a tensor or a non-empty sequence of tensors, got an empty sequence")
    return list(src)


@torch.library.register_fake("asanet::inverse_warp")
def _inverse_warp_fake(src, depth, K, src_T_tgt, padding_mode):
    batch, _, height, width = src[0].shape
    return (
        [torch.empty_like(part, memory_format=torch.contiguous_format) for part in src],
        depth.new_empty((batch, 2, height, width)),
        depth.new_empty((batch, 1, height, width)),
        depth.new_empty((batch, 1, height, width)),
    )


@torch.library.register_fake("asanet::_inverse_warp_backward")
def _inverse_warp_backward_fake(grad_warped, grad_coords, grad_z, src, depth, K, src_T_tgt, padding_mode, output_mask):
    # Gradients not asked for by output_mask come back empty, as from the kernel.
    grad_src = empty_gradients(src, output_mask[: len(src)])
    grad_depth, grad_pose = empty_gradients((depth, src_T_tgt), output_mask[len(src):])
    return list(grad_src), grad_depth, grad_pose
