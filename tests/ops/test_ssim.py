"""asanet.ops.ssim: gradients, determinism, bad input (docs/operators.md, ssim).

The kernel against the reference on the sample inputs: test_op_samples.py."""

import pytest
import torch

from asanet import ops
from asanet.ops import reference
from op_testing import (
    VECTOR_ROW_SHAPES,
    WIDE_ROW_SHAPES,
    assert_all_bitwise_equal,
    assert_close,
    assert_matches_reference_on_wide_rows,
    assert_non_finite_border_columns_propagate,
    assert_one_input_gradients_unchanged,
    gradients,
    image_pair,
    results_for_thread_counts,
)


def test_identical_images_give_one():
    x = torch.rand(2, 3, 6, 11, dtype=torch.float64)
    torch.testing.assert_close(ops.ssim(x, x), torch.ones_like(x), rtol=0, atol=1e-12)


def test_opcheck_backward():
    x, y = image_pair((1, 2, 4, 6), torch.float64)
    grad = torch.randn(1, 2, 4, 6, dtype=torch.float64)
    for output_mask in ([True, True], [True, False], [False, True]):
        torch.library.opcheck(torch.ops.asanet._ssim_backward.default, (grad, x, y, output_mask))


def test_deterministic_across_runs_and_thread_counts():
    # 640 columns: the parallel split then falls inside an image plane (halo rows recomputed).
    x, y = image_pair((1, 3, 40, 640), torch.float32, seed=5)
    grad_output = torch.randn(1, 3, 40, 640, generator=torch.Generator().manual_seed(6))
    results = results_for_thread_counts(lambda: gradients(ops.ssim, x, y, grad_output))
    assert_all_bitwise_equal(results)


@pytest.mark.reference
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


@pytest.mark.reference
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_gradient_of_one_input_only(dtype):
    # The backward skips the coefficients only the other gradient uses: the one asked for is unchanged.
    x, y = image_pair((2, 3, 9, 21), dtype, seed=3)
    grad_output = torch.randn(2, 3, 9, 21, dtype=dtype, generator=torch.Generator().manual_seed(4))
    assert_one_input_gradients_unchanged(ops.ssim, x, y, grad_output)


@pytest.mark.reference
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", WIDE_ROW_SHAPES + VECTOR_ROW_SHAPES)
def test_wide_rows_and_rows_of_whole_vectors_match_reference(shape, dtype):
    assert_matches_reference_on_wide_rows(ops.ssim, reference.ssim, shape, dtype)


@pytest.mark.reference
def test_non_finite_inputs_propagate_as_nan_on_rows_of_whole_vectors():
    assert_non_finite_border_columns_propagate(ops.ssim, reference.ssim, channels=2)
