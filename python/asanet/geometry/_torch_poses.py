"""The torch implementation of the pose maps of :mod:`asanet.geometry.poses`, for training.

:func:`asanet.geometry.so3_exp`, :func:`asanet.geometry.pose_vector_to_matrix` and
:func:`asanet.geometry.invert_pose` hand torch tensors to these functions: they are
differentiable everywhere (any ``requires_grad``), keep the input's dtype and device (integer
tensors become float64), take any leading batch dimensions and read no values, so they trace
under ``torch.compile`` and ``torch.export``. Inside the package, code that always holds tensors
(the networks) calls them directly. Conventions: docs/conventions.md, poses.
"""

from __future__ import annotations

import torch

from .._validation import check_shape, is_torch_tensor

#: Below this squared angle (rad^2) Rodrigues' coefficients use their Taylor series.
SMALL_ANGLE_SQUARED = 1e-6


def _as_floating(name: str, value: object) -> torch.Tensor:
    if not is_torch_tensor(value):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
    return value if value.is_floating_point() else value.to(torch.float64)


def skew(vector: torch.Tensor) -> torch.Tensor:
    """``(..., 3)`` -> ``(..., 3, 3)`` cross-product matrix ``[v]x`` (``[v]x w = v x w``)."""
    x, y, z = vector.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(vector.shape[:-1] + (3, 3))


def so3_exp(axis_angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula ``R = I + A [r]x + B [r]x^2`` for a batch of axis-angle vectors.

    ``A = sin(θ)/θ`` and ``B = (1 - cos θ)/θ²`` with ``θ = |r|``; below ``θ² = 1e-6`` both use
    their Taylor series (error < 1e-13), so the result and its gradient are finite and exact to
    float precision at and near ``r = 0`` (where ``R = I`` exactly).

    Args:
        axis_angle: ``(..., 3)`` rotation vectors in radians.

    Returns:
        ``(..., 3, 3)`` rotation matrices, same dtype and device.
    """
    axis_angle = _as_floating("axis_angle", axis_angle)
    check_shape("axis_angle", axis_angle, (..., 3), "(axis-angle vectors)")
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
    cross = skew(axis_angle)
    identity = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    return identity + sin_over_theta * cross + one_minus_cos_over_theta_squared * (cross @ cross)


def pose_vector_to_matrix(pose_vector: torch.Tensor) -> torch.Tensor:
    """``(..., 6)`` pose vectors ``(rx, ry, rz, tx, ty, tz)`` -> ``(..., 4, 4)`` transforms ``[R | t]``.

    The last row is ``(0, 0, 0, 1)``; differentiable everywhere.
    """
    pose_vector = _as_floating("pose_vector", pose_vector)
    check_shape("pose_vector", pose_vector, (..., 6), "(rx, ry, rz, tx, ty, tz)")
    rotation = so3_exp(pose_vector[..., :3])
    translation = pose_vector[..., 3:].unsqueeze(-1)
    top = torch.cat([rotation, translation], dim=-1)  # (..., 3, 4)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def invert_pose(a_T_b: torch.Tensor) -> torch.Tensor:
    """``b_T_a = [R^T | -R^T t]`` of rigid transforms ``a_T_b = [R | t]``, differentiably.

    The 3x3 block must be a rotation: it is transposed, not inverted (the Eigen path of
    :func:`asanet.geometry.invert_pose` inverts it exactly, Sim(3) included).

    Args:
        a_T_b: ``(..., 4, 4)`` or ``(..., 3, 4)``.

    Returns:
        ``(..., 4, 4)``, same dtype and device.
    """
    a_T_b = _as_floating("a_T_b", a_T_b)
    check_shape("a_T_b", a_T_b, [(..., 4, 4), (..., 3, 4)], "(poses [R | t])")
    rotation_inverse = a_T_b[..., :3, :3].transpose(-1, -2)
    translation = -(rotation_inverse @ a_T_b[..., :3, 3:])
    top = torch.cat([rotation_inverse, translation], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)
