"""Pure-PyTorch references of the fused operators (docs/operators.md).

These are the readable definitions: what a careful user writes with stock PyTorch ops
(Monodepth2's formulation: backproject, project, ``grid_sample(align_corners=True)``,
average-pooling SSIM). The native kernels in ``asanet._C`` must agree with them; the tests tie
the two together. They also run on devices without a native kernel (CUDA).

They do not validate their inputs: the public functions in :mod:`asanet.ops` do that first.
The one exception is the rule of which inputs :func:`auto_select` takes together, part of its
definition (:func:`check_dynamic_inputs`).
"""

from __future__ import annotations

from typing import Optional, Sequence, Union

import torch
import torch.nn.functional as F

from ..geometry._torch_poses import so3_exp
from .types import AutoSelection, GeometricWarpResult, WarpResult

#: Lower clamp of ``z``, the depth of a warped point in the source camera: points behind (or on)
#: the source camera get finite coordinates and ``valid = 0`` (docs/operators.md, inverse_warp).
#: Unrelated to DepthNet's output range, ``asanet.networks.depth.MIN_DEPTH``.
MIN_SOURCE_Z = 1e-3
#: SSIM stabilisers for images in [0, 1] (docs/operators.md, ssim).
SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2


def pixel_grid(height: int, width: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """Homogeneous pixel coordinates ``(3, H*W)``: rows ``u``, ``v``, 1; pixel centres at integers."""
    v, u = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    return torch.stack([u, v, torch.ones_like(u)]).reshape(3, height * width)


def inverse_warp(
    src: Union[torch.Tensor, Sequence[torch.Tensor]],
    depth: torch.Tensor,
    K: torch.Tensor,
    src_T_tgt: torch.Tensor,
    padding_mode: str = "border",
) -> WarpResult:
    """Warps ``src`` into the target view with target depth and a global or per-pixel pose.

    Args:
        src: ``(B, C, H, W)`` source image (any channel count), or a sequence of ``(B, C_i, H, W)``
            tensors (concatenated along the channels, sampled, and split again).
        depth: ``(B, 1, H, W)`` target-view depth (camera z, metres).
        K: ``(B, 3, 3)`` or ``(3, 3)`` intrinsics in pixels.
        src_T_tgt: ``(B, 3, 4)`` / ``(B, 4, 4)`` global or ``(B, H, W, 3, 4)`` per-pixel pose.
        padding_mode: ``"border"`` or ``"zeros"``.

    Returns:
        :class:`WarpResult` ``(warped, coords, z, valid)``; ``warped`` is a tuple matching ``src``
        when that is a sequence. Points behind the camera get ``z = MIN_SOURCE_Z`` and
        coordinates divided by that clamped depth (finite, ``valid = 0``).
    """
    if not isinstance(src, torch.Tensor):
        parts = list(src)
        result = inverse_warp(parts[0] if len(parts) == 1 else torch.cat(parts, 1), depth, K, src_T_tgt, padding_mode)
        warped = result.warped.split([part.shape[1] for part in parts], dim=1)
        return result._replace(warped=tuple(warped))
    batch, _, height, width = src.shape
    K = K.expand(batch, 3, 3) if K.dim() == 2 else K
    pixels = pixel_grid(height, width, src.dtype, src.device)  # (3, N)
    points = torch.linalg.inv(K) @ pixels * depth.reshape(batch, 1, -1)  # X = D K^-1 p, (B, 3, N)
    if src_T_tgt.dim() == 3:
        rotation, translation = src_T_tgt[:, :3, :3], src_T_tgt[:, :3, 3:]
        points_src = rotation @ points + translation  # X' = R X + t
    else:
        pose = src_T_tgt.reshape(batch, height * width, 3, 4)
        points_src = torch.einsum("bnij,bjn->bin", pose[..., :3], points) + pose[..., 3].transpose(1, 2)
    z_unclamped = points_src[:, 2:3]
    z = z_unclamped.clamp(min=MIN_SOURCE_Z)
    coords = (K @ points_src)[:, :2] / z  # (u', v') = (K X')_xy / z
    u_src, v_src = coords[:, 0], coords[:, 1]
    valid = (
        (z_unclamped[:, 0] > MIN_SOURCE_Z)
        & (u_src >= 0) & (u_src <= width - 1)
        & (v_src >= 0) & (v_src <= height - 1)
    )
    grid = torch.stack([2 * u_src / (width - 1) - 1, 2 * v_src / (height - 1) - 1], dim=-1)
    warped = F.grid_sample(
        src,
        grid.reshape(batch, height, width, 2),
        mode="bilinear",
        padding_mode=padding_mode,
        align_corners=True,
    )
    return WarpResult(
        warped,
        coords.reshape(batch, 2, height, width),
        z.reshape(batch, 1, height, width),
        valid.to(src.dtype).reshape(batch, 1, height, width),
    )


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-pixel SSIM map ``(B, C, H, W)``: 3x3 mean window, reflection padding of 1 (docs/operators.md, ssim)."""
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x = F.avg_pool2d(x, 3, 1)
    mu_y = F.avg_pool2d(y, 3, 1)
    sigma_x = F.avg_pool2d(x * x, 3, 1) - mu_x**2
    sigma_y = F.avg_pool2d(y * y, 3, 1) - mu_y**2
    sigma_xy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    numerator = (2 * mu_x * mu_y + SSIM_C1) * (2 * sigma_xy + SSIM_C2)
    denominator = (mu_x**2 + mu_y**2 + SSIM_C1) * (sigma_x + sigma_y + SSIM_C2)
    return numerator / denominator


def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """``alpha * mean_c clamp((1 - SSIM)/2, 0, 1) + (1 - alpha) * mean_c |pred - target|``, ``(B, 1, H, W)``."""
    ssim_term = ((1 - ssim(pred, target)) / 2).clamp(0, 1).mean(1, keepdim=True)
    l1_term = (pred - target).abs().mean(1, keepdim=True)
    return alpha * ssim_term + (1 - alpha) * l1_term


def geometric_error(z: torch.Tensor, interpolated_depth: torch.Tensor) -> torch.Tensor:
    """SC-SfMLearner's depth inconsistency ``|z - D'| / (z + D')`` (paper eq. 5), ``(B, 1, H, W)``."""
    return (z - interpolated_depth).abs() / (z + interpolated_depth)


def inverse_warp_geometric(
    src: Union[torch.Tensor, Sequence[torch.Tensor]],
    depth: torch.Tensor,
    K: torch.Tensor,
    src_T_tgt: torch.Tensor,
    padding_mode: str = "border",
) -> GeometricWarpResult:
    """:func:`inverse_warp` of ``src``, whose last part (or the tensor) is the ``(B, 1, H, W)``
    source depth, and the :func:`geometric_error` of its ``z`` and that sampled depth."""
    warped, _, z, _ = inverse_warp(src, depth, K, src_T_tgt, padding_mode)  # coords and valid let go at once
    sampled_depth = warped if isinstance(src, torch.Tensor) else warped[-1]
    return GeometricWarpResult(warped, geometric_error(z, sampled_depth))


def motion_field_pose(residual: torch.Tensor, src_T_tgt: torch.Tensor) -> torch.Tensor:
    """Per-pixel poses of the motion field ``exp(ΔT(p)) · T`` (docs/operators.md, motion_field_pose).

    ``residual (B, 6, H, W)`` holds ``(r, t_Δ)`` per pixel, ``src_T_tgt (B, 3, 4)`` the ego-motion;
    ``R_Δ = exp([r]x)`` (Rodrigues, :func:`asanet.geometry.pose_vector_to_matrix`), ``R^F = R_Δ R``,
    ``t^F = R_Δ t + t_Δ``. Returns ``(B, H, W, 3, 4)``.
    """
    per_pixel = residual.permute(0, 2, 3, 1)  # (B, H, W, 6)
    delta_rotation = so3_exp(per_pixel[..., :3])
    delta_translation = per_pixel[..., 3:].unsqueeze(-1)
    rotation = src_T_tgt[:, None, None, :3, :3]
    translation = src_T_tgt[:, None, None, :3, 3:]
    return torch.cat([delta_rotation @ rotation, delta_rotation @ translation + delta_translation], dim=-1)


def check_dynamic_inputs(
    pe_dynamic: Optional[torch.Tensor], ge_rigid: Optional[torch.Tensor], ge_dynamic: Optional[torch.Tensor]
) -> None:
    """The inputs :func:`auto_select` is defined for: ``M_dyn`` takes both ge terms or neither.

    ``ge_dynamic`` is given exactly when ``pe_dynamic`` and ``ge_rigid`` both are; any other
    combination raises ``ValueError`` (here, in the wrapper and in the C++ op alike).
    """
    if ge_dynamic is not None and (ge_rigid is None or pe_dynamic is None):
        raise ValueError(
            "asanet.auto_select: ge_dynamic needs ge_rigid and pe_dynamic: the dynamic test compares rigid and "
            "dynamic errors"
        )
    if ge_dynamic is None and ge_rigid is not None and pe_dynamic is not None:
        raise ValueError(
            "asanet.auto_select: ge_dynamic must be given when pe_dynamic and ge_rigid are: ge_sel would be undefined"
        )


def auto_select(
    pe_rigid: torch.Tensor,
    pe_identity: Optional[torch.Tensor] = None,
    pe_dynamic: Optional[torch.Tensor] = None,
    ge_rigid: Optional[torch.Tensor] = None,
    ge_dynamic: Optional[torch.Tensor] = None,
    eta: float = 1.2,
) -> AutoSelection:
    """Per-pixel choice between ego-motion and motion field, then the auto-mask (docs/operators.md, auto_select).

    All inputs ``(B, S, H, W)``. Paper eq. 10-13: a pixel is dynamic for source ``s`` when the
    rigid errors exceed ``eta`` times the dynamic ones; the minimum over sources then competes
    with the identity (unwarped) error, Monodepth2's auto-mask. ``ge_dynamic`` comes with
    ``pe_dynamic`` and ``ge_rigid`` or not at all (:func:`check_dynamic_inputs`).
    """
    check_dynamic_inputs(pe_dynamic, ge_rigid, ge_dynamic)
    if pe_dynamic is not None:
        dynamic = pe_rigid > eta * pe_dynamic
        if ge_dynamic is not None:
            dynamic = dynamic & (ge_rigid > eta * ge_dynamic)
        pe_selected = torch.where(dynamic, pe_dynamic, pe_rigid)
        ge_selected = torch.where(dynamic, ge_dynamic, ge_rigid) if ge_dynamic is not None else ge_rigid
    else:
        dynamic = torch.zeros_like(pe_rigid, dtype=torch.bool)
        pe_selected, ge_selected = pe_rigid, ge_rigid
    pe_min, pe_index = pe_selected.min(dim=1, keepdim=True)
    if pe_identity is not None:
        auto_mask = (pe_min < pe_identity.detach().min(dim=1, keepdim=True).values).to(pe_rigid.dtype)
    else:
        auto_mask = torch.ones_like(pe_min)
    auto_mask = auto_mask.detach()
    ge = ge_index = None
    if ge_selected is not None:
        ge_min, ge_index = ge_selected.min(dim=1, keepdim=True)
        ge = auto_mask * ge_min
    return AutoSelection(
        auto_mask * pe_min, ge, auto_mask, dynamic.to(pe_rigid.dtype), pe_index, ge_index
    )
