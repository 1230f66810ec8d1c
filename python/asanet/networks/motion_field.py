"""The per-pixel poses of the motion field (docs/method.md, networks).

Pose 6-vectors ``(rx, ry, rz, tx, ty, tz)`` and their exponential are those of
:mod:`asanet.geometry` (docs/conventions.md, poses).
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
import torch.nn.functional as F

from .. import ops
from .._validation import check_same_device_and_dtype, check_tensor, describe


def motion_field_src_T_tgt(
    residual: torch.Tensor,
    src_T_tgt: torch.Tensor,
    image_size: Optional[Sequence[int]] = None,
) -> torch.Tensor:
    """Per-pixel poses of the motion field, ``T^F(p) = exp(ΔT(p)) · T`` (docs/method.md, networks).

    The residual is upsampled bilinearly to ``image_size`` first when its resolution differs
    (``align_corners=False``, as Monodepth2 upsamples its outputs and as the resize rule of docs/conventions.md
    for intrinsics assumes), then each pixel's 6-vector is exponentiated and composed on the left
    of the ego-motion: ``R^F = R_Δ R``, ``t^F = R_Δ t + t_Δ`` (:func:`asanet.ops.motion_field_pose`,
    one fused pass). A zero residual gives the ego-motion at every pixel, exactly.

    Args:
        residual: ``(B, 6, h, w)`` motion-field residual from :class:`MotionNet` (any scale).
        src_T_tgt: ``(B, 4, 4)`` or ``(B, 3, 4)`` ego-motion, target camera to source camera.
        image_size: ``(H, W)`` of the warp; defaults to the residual's own ``(h, w)``.

    Returns:
        ``(B, H, W, 3, 4)`` per-pixel ``src_T_tgt``, the layout ``asanet.ops.inverse_warp`` takes.
    """
    check_tensor("residual", residual)
    check_tensor("src_T_tgt", src_T_tgt)
    if residual.dim() != 4 or residual.shape[1] != 6:
        raise ValueError(f"residual must be a (B, 6, h, w) tensor, got {describe(residual)}")
    batch = residual.shape[0]
    if (
        src_T_tgt.dim() != 3 or src_T_tgt.shape[0] != batch
        or src_T_tgt.shape[1] not in (3, 4) or src_T_tgt.shape[2] != 4
    ):
        raise ValueError(
            f"src_T_tgt must be a ({batch}, 4, 4) or ({batch}, 3, 4) tensor matching the residual's "
            f"batch, got {describe(src_T_tgt)}"
        )
    check_same_device_and_dtype([("residual", residual), ("src_T_tgt", src_T_tgt)])
    if image_size is not None:
        if len(image_size) != 2 or any(int(size) <= 0 for size in image_size):
            raise ValueError(f"image_size must be a positive (H, W), got {image_size!r}")
        image_size = (int(image_size[0]), int(image_size[1]))
        if tuple(residual.shape[-2:]) != image_size:
            residual = F.interpolate(residual, size=image_size, mode="bilinear", align_corners=False)
    return ops.motion_field_pose(residual, src_T_tgt)
