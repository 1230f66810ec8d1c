"""Frame-to-frame ego-motion errors: translation direction and rotation angle.

Transforms follow docs/conventions.md, poses: ``src_T_tgt`` maps target-frame points into the source frame; a batch
is ``(B, 4, 4)`` or ``(B, 3, 4)`` (rotation ``[:3, :3]``, translation ``[:3, 3]``). A monocular
estimate has an unknown scale, so the direction of its translation (a cosine) and its rotation
are what can be checked against the truth frame by frame.

Example:
    >>> import torch
    >>> pose = torch.eye(4).expand(2, 4, 4).clone(); pose[:, 2, 3] = 1.0
    >>> translation_direction_cosine(2.0 * pose, pose)
    tensor([1., 1.])
"""

from __future__ import annotations

import numpy as np
import torch


def _as_transforms(value, name: str, allowed: tuple[tuple[int, int], ...]) -> torch.Tensor:
    """Checks a batch of transforms and returns it as a floating tensor."""
    if isinstance(value, np.ndarray):
        value = torch.from_numpy(value)
    elif not isinstance(value, torch.Tensor):
        raise TypeError(f"{name}: expected a torch tensor or numpy array, got {type(value).__name__}")
    expected = " or ".join(f"(B, {rows}, {cols})" for rows, cols in allowed)
    if value.ndim != 3 or tuple(value.shape[1:]) not in allowed:
        raise ValueError(f"{name}: expected shape {expected}, got {tuple(value.shape)}")
    if not value.is_floating_point():
        raise TypeError(f"{name}: expected a floating dtype, got {value.dtype}")
    return value


def _check_pair(pred: torch.Tensor, true: torch.Tensor, pred_name: str, true_name: str) -> None:
    if pred.shape[0] != true.shape[0]:
        raise ValueError(
            f"{pred_name}: expected batch size {true.shape[0]} (that of {true_name}), got {tuple(pred.shape)}"
        )
    if pred.device != true.device:
        raise ValueError(f"{pred_name}: expected device {true.device} (that of {true_name}), got {pred.device}")


def translation_direction_cosine(pred_src_T_tgt, true_src_T_tgt, eps: float = 1e-12) -> torch.Tensor:
    """Cosine of the angle between predicted and true translations (scale-free direction check).

    ``cos = <t_pred, t_true> / (|t_pred| |t_true|)`` with ``t = src_T_tgt[:, :3, 3]``, clamped to
    ``[-1, 1]``: 1 when the estimate moves the right way, -1 when backwards, 0 when orthogonal.

    Args:
        pred_src_T_tgt: ``(B, 4, 4)`` or ``(B, 3, 4)`` predicted transforms.
        true_src_T_tgt: ``(B, 4, 4)`` or ``(B, 3, 4)`` true transforms (same B and device).
        eps: translations with a norm below ``eps`` (metres, or the prediction's unit) have no
            direction.

    Returns:
        ``(B,)`` cosines in the promoted dtype of the inputs; NaN where either translation's norm
        is below ``eps``.

    Raises:
        ValueError: on a bad shape, batch size or device mismatch, or a negative ``eps``.
        TypeError: if an input is not a floating tensor/array.
    """
    allowed = ((3, 4), (4, 4))
    pred = _as_transforms(pred_src_T_tgt, "pred_src_T_tgt", allowed)
    true = _as_transforms(true_src_T_tgt, "true_src_T_tgt", allowed)
    _check_pair(pred, true, "pred_src_T_tgt", "true_src_T_tgt")
    if not eps >= 0.0:
        raise ValueError(f"eps: expected a non-negative number, got {eps!r}")
    dtype = torch.promote_types(pred.dtype, true.dtype)
    pred_translation = pred[:, :3, 3].to(dtype)
    true_translation = true[:, :3, 3].to(dtype)
    pred_norm = torch.linalg.vector_norm(pred_translation, dim=1)
    true_norm = torch.linalg.vector_norm(true_translation, dim=1)
    defined = (pred_norm >= eps) & (true_norm >= eps)
    # Dividing by 1 where undefined keeps the arithmetic finite; those entries become NaN below.
    denominator = torch.where(defined, pred_norm * true_norm, torch.ones_like(pred_norm))
    cosine = ((pred_translation * true_translation).sum(dim=1) / denominator).clamp(-1.0, 1.0)
    return torch.where(defined, cosine, torch.full_like(cosine, float("nan")))


def rotation_angle_error(pred, true) -> torch.Tensor:
    """Angle of the rotation between a predicted and a true transform (KITTI devkit formula).

    ``angle = acos(clamp((trace(R_pred^T R_true) - 1) / 2, -1, 1))``: the rotation angle of
    ``pred^-1 true``. In float32 angles below about 5e-4 rad are not resolved (acos near 1).

    Args:
        pred: ``(B, 4, 4)``, ``(B, 3, 4)`` or ``(B, 3, 3)`` predicted transforms or rotations.
        true: ``(B, 4, 4)``, ``(B, 3, 4)`` or ``(B, 3, 3)`` true ones (same B and device).

    Returns:
        ``(B,)`` angles in radians, in ``[0, pi]``, in the promoted dtype of the inputs.

    Raises:
        ValueError: on a bad shape, batch size or device mismatch.
        TypeError: if an input is not a floating tensor/array.
    """
    allowed = ((3, 3), (3, 4), (4, 4))
    pred_transform = _as_transforms(pred, "pred", allowed)
    true_transform = _as_transforms(true, "true", allowed)
    _check_pair(pred_transform, true_transform, "pred", "true")
    dtype = torch.promote_types(pred_transform.dtype, true_transform.dtype)
    pred_rotation = pred_transform[:, :3, :3].to(dtype)
    true_rotation = true_transform[:, :3, :3].to(dtype)
    # trace(A^T B) = sum_ij A_ij B_ij: no matrix product needed.
    trace = (pred_rotation * true_rotation).sum(dim=(1, 2))
    return torch.acos(((trace - 1.0) / 2.0).clamp(-1.0, 1.0))
