"""Which implementation of an operator runs: the native CPU kernel or the pure-PyTorch reference."""

from __future__ import annotations

import torch


def uses_native_kernel(tensor: torch.Tensor) -> bool:
    """The native kernels are CPU kernels; other devices (CUDA) run the pure-PyTorch reference."""
    return tensor.device.type == "cpu"


def values_checkable() -> bool:
    """Value checks read data, which ``torch.compile`` cannot trace: run them only in eager mode."""
    return not torch.compiler.is_compiling()
