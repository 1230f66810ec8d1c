"""asanet.ops.ssim: kernel vs reference, gradients, determinism, bad input (SPEC §3.2)."""

import os
import subprocess
import sys
import textwrap

import pytest
import torch

from asanet import ops
from asanet.ops import reference
from op_testing import IMAGE_SHAPES as SHAPES
from op_testing import (
    assert_all_bitwise_equal,
    assert_close,
    assert_one_input_gradients_unchanged,
    gradients,
    image_pair,
    results_for_thread_counts,
)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("layout", ["contiguous", "channels_last", "sliced"])
def test_matches_reference(dtype, shape, layout):
    x, y = image_pair(shape, dtype, layout)
    grad_output = torch.randn(shape, dtype=dtype, generator=torch.Generator().manual_seed(1))
    native, native_grad_x, native_grad_y = gradients(ops.ssim, x, y, grad_output)
    expected, expected_grad_x, expected_grad_y = gradients(reference.ssim, x, y, grad_output)
    assert native.shape == shape and native.is_contiguous()
    assert_close(native, expected, dtype)
    assert_close(native_grad_x, expected_grad_x, dtype, relative_to=expected_grad_x)
    assert_close(native_grad_y, expected_grad_y, dtype, relative_to=expected_grad_y)


def test_identical_images_give_one():
    x = torch.rand(2, 3, 6, 11, dtype=torch.float64)
    torch.testing.assert_close(ops.ssim(x, x), torch.ones_like(x), rtol=0, atol=1e-12)


def test_generic_build_matches_reference():
    """The generic (non-AVX2) kernel copy, chosen when ATen's capability is 'default'."""
    script = textwrap.dedent(
        """
        import torch
        from asanet import ops
        from asanet.ops import reference
        assert torch.backends.cpu.get_cpu_capability() == "DEFAULT"
        generator = torch.Generator().manual_seed(0)
        for dtype, tolerance in ((torch.float32, 1e-5), (torch.float64, 1e-10)):
            x, y = (torch.rand(2, 3, 9, 37, dtype=dtype, generator=generator).requires_grad_() for _ in range(2))
            for function, name in ((ops.ssim, "ssim"), (ops.photometric_error, "photometric_error")):
                native, expected = function(x, y), getattr(reference, name)(x, y)
                torch.testing.assert_close(native, expected, rtol=0, atol=tolerance)
                grad = torch.randn(native.shape, dtype=dtype, generator=generator)
                for got, want in zip(torch.autograd.grad(native, (x, y), grad), torch.autograd.grad(expected, (x, y), grad)):
                    torch.testing.assert_close(got, want, rtol=0, atol=tolerance * max(1.0, float(want.abs().max())))
        print("generic ok")
        """
    )
    environment = dict(os.environ, ATEN_CPU_CAPABILITY="default")
    result = subprocess.run([sys.executable, "-c", script], env=environment, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "generic ok" in result.stdout


@pytest.mark.parametrize("shape", [(1, 2, 5, 6), (1, 1, 2, 3), (2, 1, 3, 2)])
def test_gradcheck(shape):
    x, y = image_pair(shape, torch.float64, seed=3)
    x.requires_grad_()
    y.requires_grad_()
    assert torch.autograd.gradcheck(ops.ssim, (x, y))
    assert torch.autograd.gradcheck(lambda x: ops.ssim(x, y.detach()), (x,))
    assert torch.autograd.gradcheck(lambda y: ops.ssim(x.detach(), y), (y,))


@pytest.mark.parametrize("requires_grad", [(True, True), (True, False), (False, True), (False, False)])
def test_opcheck(requires_grad):
    x, y = image_pair((2, 3, 5, 7), torch.float64)
    x.requires_grad_(requires_grad[0])
    y.requires_grad_(requires_grad[1])
    torch.library.opcheck(torch.ops.asanet.ssim.default, (x, y))


def test_opcheck_backward():
    x, y = image_pair((1, 2, 4, 6), torch.float64)
    grad = torch.randn(1, 2, 4, 6, dtype=torch.float64)
    for output_mask in ([True, True], [True, False], [False, True]):
        torch.library.opcheck(torch.ops.asanet.ssim_backward.default, (grad, x, y, output_mask))


def test_torch_compile_matches_eager():
    """fullgraph tracing through the fake kernels and the registered autograd (aot_eager: the
    inductor backend adds a C++ compile of its own, far beyond this file's time budget)."""
    x, y = image_pair((2, 3, 8, 12), torch.float32, layout="channels_last")

    def loss(x, y):
        return (1 - ops.ssim(x, y)).mean()

    compiled = torch.compile(loss, fullgraph=True, backend="aot_eager")
    eager_value, eager_grad_x, eager_grad_y = gradients(loss, x, y, torch.tensor(1.0))
    compiled_value, compiled_grad_x, compiled_grad_y = gradients(compiled, x, y, torch.tensor(1.0))
    torch.testing.assert_close(compiled_value, eager_value, rtol=0, atol=1e-6)
    torch.testing.assert_close(compiled_grad_x, eager_grad_x, rtol=0, atol=1e-7)
    torch.testing.assert_close(compiled_grad_y, eager_grad_y, rtol=0, atol=1e-7)


def test_deterministic_across_runs_and_thread_counts():
    # 640 columns: the parallel split then falls inside an image plane (halo rows recomputed).
    x, y = image_pair((1, 3, 40, 640), torch.float32, seed=5)
    grad_output = torch.randn(1, 3, 40, 640, generator=torch.Generator().manual_seed(6))
    results = results_for_thread_counts(lambda: gradients(ops.ssim, x, y, grad_output))
    assert_all_bitwise_equal(results)


def test_non_finite_inputs_propagate_as_nan():
    x, y = image_pair((1, 2, 6, 20), torch.float64)
    x[0, 0, 2, 5] = float("nan")
    y[0, 1, 0, 0] = float("inf")
    native, expected = ops.ssim(x, y), reference.ssim(x, y)
    assert torch.equal(torch.isnan(native), torch.isnan(expected))
    assert bool(torch.isnan(native[0, 0, 1:4, 4:7]).all()) and bool(torch.isnan(native[0, 1, 0:2, 0:2]).all())
    finite = torch.isfinite(expected)
    assert_close(native[finite], expected[finite], torch.float64)
    x.requires_grad_()
    grad_x, = torch.autograd.grad(ops.ssim(x, y).sum(), x)
    assert bool(torch.isnan(grad_x[0, 0, 2, 5]))


@pytest.mark.parametrize(
    "x, y, error, match",
    [
        (torch.rand(3, 4, 5), torch.rand(3, 4, 5), ValueError, "x must have 4 dimensions"),
        (torch.rand(1, 3, 4, 5), torch.rand(1, 3, 4, 6), ValueError, "y must have shape"),
        (torch.rand(1, 3, 4, 5), torch.rand(1, 2, 4, 5), ValueError, "y must have shape"),
        (torch.ones(1, 3, 4, 5, dtype=torch.int64), torch.ones(1, 3, 4, 5), TypeError, "x must be float32 or float64"),
        (torch.rand(1, 3, 4, 5).half(), torch.rand(1, 3, 4, 5).half(), TypeError, "x must be float32 or float64"),
        (torch.rand(1, 3, 4, 5), torch.rand(1, 3, 4, 5).half(), TypeError, "y must be float32 or float64"),
        (torch.rand(1, 3, 4, 5), torch.rand(1, 3, 4, 5, dtype=torch.float64), TypeError, "y has dtype"),
        (torch.rand(0, 3, 4, 5), torch.rand(0, 3, 4, 5), ValueError, "x must not be empty"),
        (torch.rand(1, 3, 1, 5), torch.rand(1, 3, 1, 5), ValueError, "x must be at least 2x2"),
        (torch.rand(1, 3, 4, 1), torch.rand(1, 3, 4, 1), ValueError, "x must be at least 2x2"),
        ([[0.5]], torch.rand(1, 3, 4, 5), TypeError, "x must be a torch.Tensor"),
    ],
)
def test_bad_input_raises(x, y, error, match):
    with pytest.raises(error, match=match):
        ops.ssim(x, y)


@pytest.mark.parametrize(
    "x, y, error",
    [
        (torch.rand(1, 3, 4), torch.rand(1, 3, 4), ValueError),
        (torch.rand(1, 3, 1, 4), torch.rand(1, 3, 1, 4), ValueError),
        (torch.ones(1, 3, 4, 4, dtype=torch.int32), torch.ones(1, 3, 4, 4, dtype=torch.int32), TypeError),
        (torch.rand(1, 3, 4, 4), torch.rand(1, 3, 4, 4, dtype=torch.float64), TypeError),
        (torch.rand(1, 3, 4, 4), torch.rand(1, 3, 4, 5), ValueError),
    ],
)
def test_direct_op_call_rejects_bad_input(x, y, error):
    """The registered op itself refuses what the kernel cannot handle (no crash, no bad read)."""
    with pytest.raises(error, match="^asanet.ssim: "):
        torch.ops.asanet.ssim(x, y)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_gradient_of_one_input_only(dtype):
    # The backward skips the coefficients only the other gradient uses: the one asked for is unchanged.
    x, y = image_pair((2, 3, 9, 21), dtype, seed=3)
    grad_output = torch.randn(2, 3, 9, 21, dtype=dtype, generator=torch.Generator().manual_seed(4))
    assert_one_input_gradients_unchanged(ops.ssim, x, y, grad_output)
