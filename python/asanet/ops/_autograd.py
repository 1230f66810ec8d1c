"""Autograd and fake-kernel helpers shared by the two-input operators (ssim, photometric_error,
geometric_error): their backward ops all take ``(grad, first, second, *constants, output_mask)``
and return the two input gradients, empty where ``output_mask`` did not ask for them.
:func:`empty_gradients` also makes the fake gradients of ``inverse_warp_backward``."""

from __future__ import annotations

from typing import Callable, Sequence

import torch


def empty_gradients(inputs: Sequence[torch.Tensor], output_mask: Sequence[bool]) -> tuple:
    """Fake gradients of a backward op: full-size where asked for by output_mask, else empty."""
    return tuple(
        torch.empty_like(tensor, memory_format=torch.contiguous_format) if needed else tensor.new_empty((0,))
        for tensor, needed in zip(inputs, output_mask)
    )


def register_pair_autograd(op_name: str, backward_op: Callable) -> None:
    """Registers autograd for ``op(first, second, *constants)`` through its backward op
    ``backward_op(grad, first, second, *constants, output_mask)``; the constants get no gradient,
    and only the gradients autograd needs are computed."""

    def setup_context(ctx, inputs, output):
        ctx.save_for_backward(*inputs[:2])
        ctx.constants = tuple(inputs[2:])

    def backward(ctx, grad):
        first, second = ctx.saved_tensors
        output_mask = [ctx.needs_input_grad[0], ctx.needs_input_grad[1]]
        gradients = backward_op(grad, first, second, *ctx.constants, output_mask)
        needed = tuple(gradient if asked else None for gradient, asked in zip(gradients, output_mask))
        return needed + (None,) * len(ctx.constants)

    torch.library.register_autograd(op_name, backward, setup_context=setup_context)
