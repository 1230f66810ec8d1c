"""Fused operators of the view-synthesis objective (docs/operators.md).

``inverse_warp``, ``ssim``, ``photometric_error`` and ``auto_select``, the
geometric error of paper eq. 5 (``geometric_error``, and ``inverse_warp_geometric``: the warp and
that error in one pass) and the per-pixel poses of the motion field
(``motion_field_pose``) are torch custom ops
(``torch.ops.asanet.*``) with C++/ATen CPU kernels and hand-written backward passes; they work
under ``torch.compile(fullgraph=True)``. On devices without a native kernel (CUDA) they run the
pure-PyTorch definitions in :mod:`asanet.ops.reference`. :func:`kernel_builds` names the build
(generic, AVX2, AVX-512) of each CPU kernel that runs on this machine.
"""

from .._native import kernel_builds, load_ops_library

load_ops_library()

from . import reference  # noqa: E402
from .auto_select import auto_select  # noqa: E402
from .geometric_error import geometric_error  # noqa: E402
from .inverse_warp import inverse_warp  # noqa: E402
from .inverse_warp_geometric import inverse_warp_geometric  # noqa: E402
from .motion_field_pose import motion_field_pose  # noqa: E402
from .photometric_error import photometric_error  # noqa: E402
from .ssim import ssim  # noqa: E402
from .types import AutoSelection, GeometricWarpResult, WarpResult  # noqa: E402

__all__ = [
    "AutoSelection",
    "GeometricWarpResult",
    "WarpResult",
    "auto_select",
    "geometric_error",
    "inverse_warp",
    "inverse_warp_geometric",
    "kernel_builds",
    "motion_field_pose",
    "photometric_error",
    "reference",
    "ssim",
]
