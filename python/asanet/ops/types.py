"""Named results of the fused operators."""

from __future__ import annotations

from typing import NamedTuple, Optional, Tuple, Union

import torch


class WarpResult(NamedTuple):
    """Result of :func:`asanet.ops.inverse_warp` (docs/operators.md, inverse_warp).

    Attributes:
        warped: ``(B, C, H, W)`` source sampled at the projected coordinates.
        coords: ``(B, 2, H, W)`` projected pixel coordinates ``(u', v')`` in the source image;
            the optical flow is ``coords - (u, v)``.
        z: ``(B, 1, H, W)`` depth of each target point in the source camera, clamped below at ``MIN_SOURCE_Z = 1e-3``
            (:mod:`asanet.ops.reference`).
        valid: ``(B, 1, H, W)`` 1 where the unclamped depth is above 1e-3 and ``(u', v')`` lies
            in ``[0, W-1] x [0, H-1]``, else 0 (same dtype as ``src``, no gradient).
    """

    warped: torch.Tensor
    coords: torch.Tensor
    z: torch.Tensor
    valid: torch.Tensor


class GeometricWarpResult(NamedTuple):
    """Result of :func:`asanet.ops.inverse_warp_geometric` (docs/operators.md,
    inverse_warp_geometric).

    Attributes:
        warped: the parts of ``src`` sampled at the projected coordinates, as
            :attr:`WarpResult.warped` (a tensor for a tensor ``src``, else a tuple); the last part
            (or the tensor) is the sampled source depth ``D'``.
        geometric_error: ``(B, 1, H, W)`` ``|z - D'| / (z + D')`` (paper eq. 5), with ``z`` the
            depth of each target point in the source camera (:attr:`WarpResult.z`).
    """

    warped: Union[torch.Tensor, Tuple[torch.Tensor, ...]]
    geometric_error: torch.Tensor


class AutoSelection(NamedTuple):
    """Result of :func:`asanet.ops.auto_select` (docs/operators.md, auto_select; paper eq. 10-13).

    Attributes:
        pe: ``(B, 1, H, W)`` ``auto_mask * min_s pe_sel[s]``.
        ge: ``(B, 1, H, W)`` ``auto_mask * min_s ge_sel[s]``, or None without ge inputs.
        auto_mask: ``(B, 1, H, W)`` 1 where the selected error beats the identity error.
        dynamic_mask: ``(B, S, H, W)`` 1 where the motion field explains the pixel better; without
            ``pe_dynamic`` the native path returns a broadcast zero (stride 0).
        pe_index: ``(B, 1, H, W)`` int64 source index of the photometric minimum.
        ge_index: ``(B, 1, H, W)`` int64 source index of the geometric minimum, or None.
    """

    pe: torch.Tensor
    ge: Optional[torch.Tensor]
    auto_mask: torch.Tensor
    dynamic_mask: torch.Tensor
    pe_index: torch.Tensor
    ge_index: Optional[torch.Tensor]
