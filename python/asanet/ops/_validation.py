"""Input checks at the boundary of the public operators.

Each check raises ``TypeError`` (not a tensor, wrong dtype) or ``ValueError`` (shape, size,
device, value) with a message that starts with the operator (``asanet.inverse_warp: ``) and names
the argument, what was expected and what was given. The C++ ops run the same checks with the
same messages (``csrc/ops/common/checks.h``), so that a direct ``torch.ops.asanet`` call fails as
the wrapper does. The kernels trust inputs that passed these checks.
"""

from __future__ import annotations

from typing import Iterable, Optional, Sequence

import torch

from .._validation import check_same_device_and_dtype as shared_check_same_device_and_dtype
from .._validation import describe

FLOATING_DTYPES = (torch.float32, torch.float64)


def check_float_tensor(op: str, name: str, tensor: object, ndims: Sequence[int]) -> torch.Tensor:
    """Checks ``tensor`` is a non-empty float32/float64 tensor with one of the ranks ``ndims``."""
    if not isinstance(tensor, torch.Tensor):
        raise TypeError(f"{op}: {name} must be a torch.Tensor, got {type(tensor).__name__}")
    if tensor.dtype not in FLOATING_DTYPES:
        raise TypeError(f"{op}: {name} must be float32 or float64, got {tensor.dtype}")
    if tensor.dim() not in ndims:
        ranks = " or ".join(str(n) for n in ndims)
        raise ValueError(f"{op}: {name} must have {ranks} dimensions, got {describe(tensor)}")
    if tensor.numel() == 0:
        raise ValueError(f"{op}: {name} must not be empty, got {describe(tensor)}")
    return tensor


def check_shape(op: str, name: str, tensor: torch.Tensor, expected: Sequence[Optional[int]], meaning: str) -> None:
    """Checks ``tensor.shape`` against ``expected`` (None matches any size)."""
    if len(expected) != tensor.dim() or any(
        want is not None and want != got for want, got in zip(expected, tensor.shape)
    ):
        pattern = "(" + ", ".join("*" if e is None else str(e) for e in expected) + ")"
        raise ValueError(f"{op}: {name} must have shape {pattern} {meaning}, got {describe(tensor)}")


def check_same_device_and_dtype(op: str, named: Iterable[tuple[str, Optional[torch.Tensor]]]) -> None:
    """Checks that all given tensors share the first one's device and dtype (message prefixed by ``op``)."""
    shared_check_same_device_and_dtype(named, op)


def check_min_image_size(op: str, name: str, tensor: torch.Tensor) -> None:
    """Bilinear sampling with ``align_corners=True`` and reflection padding need ``H, W >= 2``."""
    height, width = tensor.shape[-2:]
    if height < 2 or width < 2:
        raise ValueError(f"{op}: {name} must be at least 2x2 pixels (H, W >= 2), got {describe(tensor)}")


def values_checkable() -> bool:
    """Value checks read data, which ``torch.compile`` cannot trace: run them only in eager mode."""
    return not torch.compiler.is_compiling()


def uses_native_kernel(tensor: torch.Tensor) -> bool:
    """The native kernels are CPU kernels; other devices (CUDA) run the pure-PyTorch reference."""
    return tensor.device.type == "cpu"
