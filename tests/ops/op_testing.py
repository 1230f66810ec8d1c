"""Helpers shared by the operator tests: tolerances, random images, comparisons, thread counts."""

from __future__ import annotations

from typing import Callable, Sequence

import torch

#: Agreement with the pure-PyTorch references (the issue's bar).
TOLERANCE = {torch.float32: 1e-5, torch.float64: 1e-10}

# 2x2 and 3-wide images exercise every reflection border case; odd and wider sizes leave vector
# tails; 41 columns span several vector chunks.
IMAGE_SHAPES = [(1, 1, 2, 2), (2, 3, 7, 9), (1, 4, 3, 33), (2, 1, 12, 41), (1, 3, 2, 17), (1, 2, 5, 3)]


def image_pair(shape, dtype, layout="contiguous", seed=0):
    """Two random ``(B, C, H, W)`` images in [0, 1], contiguous or as non-contiguous views."""
    generator = torch.Generator().manual_seed(seed)
    batch, channels, height, width = shape

    def make():
        if layout == "channels_last":  # a permuted view
            return torch.rand(batch, height, width, channels, dtype=dtype, generator=generator).permute(0, 3, 1, 2)
        if layout == "sliced":  # strided in every spatial dimension, offset storage
            big = torch.rand(batch, channels + 1, 2 * height + 1, 2 * width + 1, dtype=dtype, generator=generator)
            return big[:, 1:, 1::2, 1::2]
        return torch.rand(shape, dtype=dtype, generator=generator)

    first, second = make(), make()
    if layout == "sliced" or (layout == "channels_last" and channels > 1):
        assert not (first.is_contiguous() or second.is_contiguous())
    return first, second


def assert_close(actual, expected, dtype, relative_to=None, rtol=0.0):
    """Absolute tolerance per dtype, scaled by the largest magnitude of ``relative_to`` (gradients)."""
    tolerance = TOLERANCE[dtype]
    scale = 1.0 if relative_to is None else max(1.0, float(relative_to.abs().max()))
    torch.testing.assert_close(actual, expected, rtol=rtol, atol=tolerance * scale)


def gradients(function, first, second, grad_output):
    """``function(first, second)`` and its gradients with respect to both inputs."""
    first = first.detach().requires_grad_()
    second = second.detach().requires_grad_()
    output = function(first, second)
    grad_first, grad_second = torch.autograd.grad(output, (first, second), grad_output)
    return output.detach(), grad_first, grad_second


def assert_one_input_gradients_unchanged(function, first, second, grad_output):
    """The gradient of one input alone is bitwise the one computed together with the other's."""
    _, both_first, both_second = gradients(function, first, second, grad_output)
    leaf = first.detach().clone().requires_grad_()
    (only_first,) = torch.autograd.grad(function(leaf, second), leaf, grad_output)
    assert torch.equal(only_first, both_first)
    leaf = second.detach().clone().requires_grad_()
    (only_second,) = torch.autograd.grad(function(first, leaf), leaf, grad_output)
    assert torch.equal(only_second, both_second)


def results_for_thread_counts(compute: Callable[[], Sequence[torch.Tensor]], counts=(1, 2, 2, 1)) -> list:
    """Runs ``compute`` once per thread count (restoring the count afterwards)."""
    threads = torch.get_num_threads()
    try:
        results = []
        for count in counts:
            torch.set_num_threads(count)
            results.append(list(compute()))
        return results
    finally:
        torch.set_num_threads(threads)


def assert_all_bitwise_equal(results: list) -> None:
    """Every run's tensors equal the first run's, bit for bit."""
    for other in results[1:]:
        for got, first in zip(other, results[0]):
            assert torch.equal(got, first)
