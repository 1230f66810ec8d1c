"""Which implementation of an operator runs: the native CPU kernel or the pure-PyTorch reference,
and when the wrapper checks its inputs."""

from __future__ import annotations

from typing import Callable, Optional, Sequence, TypeVar

import torch

Result = TypeVar("Result")


def uses_native_kernel(tensor: torch.Tensor) -> bool:
    """The native kernels are CPU kernels; other devices (CUDA) run the pure-PyTorch reference."""
    return tensor.device.type == "cpu"


def values_checkable() -> bool:
    """Value checks read data, which ``torch.compile`` cannot trace: run them only in eager mode."""
    return not torch.compiler.is_compiling()


def dispatch(
    tensors: Sequence[Optional[torch.Tensor]],
    check_inputs: Callable[[], None],
    native: Callable[[], Result],
    reference: Callable[[], Result],
) -> Result:
    """Runs an operator's native kernel or its reference, with the wrapper's input checks.

    ``tensors`` are the operator's tensor inputs (None for one not given): a CPU tensor first
    takes the native kernel, a tensor on another device the reference. ``check_inputs`` raises
    the wrapper's error for a bad input; ``native`` and ``reference`` compute the result.

    In eager mode with every tensor on the CPU the native op is called before the wrapper's
    checks: the CPU ops run the same checks, in the same order and with the same messages
    (csrc/ops/common/checks.h), before they allocate or compute anything, so on valid inputs the
    wrapper's checks would repeat them, at a cost that shows at small images (docs/performance.md,
    operator overhead). Only when the op raises do the wrapper's checks run, so that a
    bad input gets the wrapper's message, also an argument that the op's schema cannot take (a
    padding_mode that is not a string, say); an error that they do not explain (out of memory) is
    raised as it came. Traced by
    ``torch.compile``, where the ops run as fake kernels that check nothing, with inputs on
    several devices (a meta tensor would take the op's fake kernel), and for the reference, the
    checks come first.
    """
    if all(tensor is None or (isinstance(tensor, torch.Tensor) and tensor.is_cpu) for tensor in tensors) and (
        not torch.compiler.is_compiling()
    ):
        try:
            return native()
        except Exception:
            check_inputs()
            raise
    check_inputs()
    return native() if uses_native_kernel(tensors[0]) else reference()
