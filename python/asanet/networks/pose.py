"""6-vector poses to rigid transforms, and the per-pixel motion field (docs/method.md, networks).

A pose 6-vector is ``(rx, ry, rz, tx, ty, tz)``: an axis-angle rotation ``r`` (radians, angle
``|r|`` about ``r / |r|``), then a translation ``t`` (the units of depth); the transform is
``[R | t]`` with ``R = exp([r]x)`` (Rodrigues).
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
import torch.nn.functional as F

from ._validation import check_floating_tensor, check_same_dtype_and_device, describe

#: Below this squared angle (rad^2) Rodrigues' coefficients use their Taylor series.
SMALL_ANGLE_SQUARED = 1e-6


def _skew(vector: torch.Tensor) -> torch.Tensor:
    """``(..., 3)`` -> ``(..., 3, 3)`` cross-product matrix ``[v]x`` (``[v]x w = v x w``)."""
    x, y, z = vector.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack(
        [zero, -z, y, z, zero, -x, -y, x, zero], dim=-1
    ).reshape(vector.shape[:-1] + (3, 3))


def axis_angle_to_rotation_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula ``R = I + A [r]x + B [r]x^2`` for a batch of axis-angle vectors.

    ``A = sin(θ)/θ`` and ``B = (1 - cos θ)/θ²`` with ``θ = |r|``; below ``θ² = 1e-6`` both use
    their Taylor series (error < 1e-13), so the result and its gradient are finite and exact to
    float precision at and near ``r = 0`` (where ``R = I`` exactly).

    Args:
        axis_angle: ``(..., 3)`` rotation vectors in radians.

    Returns:
        ``(..., 3, 3)`` rotation matrices, same dtype and device.
    """
    check_floating_tensor("axis_angle", axis_angle)
    if axis_angle.dim() < 1 or axis_angle.shape[-1] != 3:
        raise ValueError(f"axis_angle must have shape (..., 3), got {describe(axis_angle)}")
    theta_squared = (axis_angle * axis_angle).sum(-1, keepdim=True).unsqueeze(-1)  # (..., 1, 1)
    small = theta_squared < SMALL_ANGLE_SQUARED
    # Keep the exact branch away from θ = 0 so that its (discarded) gradient stays finite.
    safe_theta_squared = torch.where(small, torch.ones_like(theta_squared), theta_squared)
    safe_theta = torch.sqrt(safe_theta_squared)
    sin_over_theta = torch.where(
        small, 1.0 - theta_squared / 6.0 + theta_squared * theta_squared / 120.0,
        torch.sin(safe_theta) / safe_theta,
    )
    one_minus_cos_over_theta_squared = torch.where(
        small, 0.5 - theta_squared / 24.0 + theta_squared * theta_squared / 720.0,
        (1.0 - torch.cos(safe_theta)) / safe_theta_squared,
    )
    skew = _skew(axis_angle)
    identity = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    return identity + sin_over_theta * skew + one_minus_cos_over_theta_squared * (skew @ skew)


def pose_vector_to_matrix(pose_vector: torch.Tensor) -> torch.Tensor:
    """Turns 6-vector poses ``(rx, ry, rz, tx, ty, tz)`` into 4x4 rigid transforms ``[R | t]``.

    The differentiable torch version, for training. :func:`asanet.geometry.pose_vector_to_matrix`
    gives the same transform in float64 through the Eigen module (numpy or tensors without
    grad), for evaluation and trajectory work.

    Args:
        pose_vector: ``(..., 6)``; rotation (axis-angle, radians) first, then translation.

    Returns:
        ``(..., 4, 4)`` transforms with last row ``(0, 0, 0, 1)``; differentiable everywhere.

    Example:
        >>> T = pose_vector_to_matrix(torch.tensor([[0.0, 0.0, 0.0, 1.0, 2.0, 3.0]]))
        >>> T[0, :3, 3].tolist()
        [1.0, 2.0, 3.0]
    """
    check_floating_tensor("pose_vector", pose_vector)
    if pose_vector.dim() < 1 or pose_vector.shape[-1] != 6:
        raise ValueError(f"pose_vector must have shape (..., 6), got {describe(pose_vector)}")
    rotation = axis_angle_to_rotation_matrix(pose_vector[..., :3])
    translation = pose_vector[..., 3:].unsqueeze(-1)
    top = torch.cat([rotation, translation], dim=-1)  # (..., 3, 4)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def motion_field_src_T_tgt(
    residual: torch.Tensor,
    src_T_tgt: torch.Tensor,
    image_size: Optional[Sequence[int]] = None,
) -> torch.Tensor:
    """Per-pixel poses of the motion field, ``T^F(p) = exp(ΔT(p)) · T`` (docs/method.md, networks).

    The residual is upsampled bilinearly to ``image_size`` first when its resolution differs
    (``align_corners=False``, as Monodepth2 upsamples its outputs and as the resize rule of docs/conventions.md
    for intrinsics assumes), then each pixel's 6-vector is exponentiated and composed on the left
    of the ego-motion: ``R^F = R_Δ R``, ``t^F = R_Δ t + t_Δ``. A zero residual gives the
    ego-motion at every pixel, exactly.

    Args:
        residual: ``(B, 6, h, w)`` motion-field residual from :class:`MotionNet` (any scale).
        src_T_tgt: ``(B, 4, 4)`` or ``(B, 3, 4)`` ego-motion, target camera to source camera.
        image_size: ``(H, W)`` of the warp; defaults to the residual's own ``(h, w)``.

    Returns:
        ``(B, H, W, 3, 4)`` per-pixel ``src_T_tgt``, the layout ``asanet.ops.inverse_warp`` takes.
    """
    check_floating_tensor("residual", residual)
    check_floating_tensor("src_T_tgt", src_T_tgt)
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
    check_same_dtype_and_device("residual", residual, "src_T_tgt", src_T_tgt)
    if image_size is not None:
        if len(image_size) != 2 or any(int(size) <= 0 for size in image_size):
            raise ValueError(f"image_size must be a positive (H, W), got {image_size!r}")
        image_size = (int(image_size[0]), int(image_size[1]))
        if tuple(residual.shape[-2:]) != image_size:
            residual = F.interpolate(residual, size=image_size, mode="bilinear", align_corners=False)
    per_pixel = residual.permute(0, 2, 3, 1)  # (B, H, W, 6)
    delta_rotation = axis_angle_to_rotation_matrix(per_pixel[..., :3])  # (B, H, W, 3, 3)
    delta_translation = per_pixel[..., 3:].unsqueeze(-1)  # (B, H, W, 3, 1)
    rotation = src_T_tgt[:, None, None, :3, :3]
    translation = src_T_tgt[:, None, None, :3, 3:]
    composed_rotation = delta_rotation @ rotation
    composed_translation = delta_rotation @ translation + delta_translation
    return torch.cat([composed_rotation, composed_translation], dim=-1)
