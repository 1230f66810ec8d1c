"""asanet.ops.photometric_error: gradients, determinism, bad input (docs/operators.md, photometric_error).

The kernel against the reference on the sample inputs: test_op_samples.py."""

import pytest
import torch

from asanet import ops
from asanet.ops import reference
from op_testing import (
    VECTOR_ROW_SHAPES,
    WIDE_ROW_SHAPES,
    assert_all_bitwise_equal,
    assert_all_close,
    assert_close,
    assert_matches_reference_on_wide_rows,
    assert_non_finite_border_columns_propagate,
    assert_one_input_gradients_unchanged,
    gradients,
    image_pair,
    reference_gradients,
    results_for_thread_counts,
)


def compare_with_reference(pred, target, alpha):
    dtype = pred.dtype
    batch, _, height, width = pred.shape
    grad_output = torch.randn(batch, 1, height, width, dtype=dtype, generator=torch.Generator().manual_seed(1))

    def native_function(p, t):
        return ops.photometric_error(p, t, alpha)

    def reference_function(p, t):
        return reference.photometric_error(p, t, alpha)

    native = gradients(native_function, pred, target, grad_output)
    assert native[0].shape == (batch, 1, height, width)
    assert_all_close(native, *reference_gradients(reference_function, pred, target, grad_output), dtype)


def test_gradient_conventions_at_kinks():
    """Identical images: SSIM = 1 so (1 - SSIM)/2 = 0 sits on the clamp's lower bound (gradient
    passes, inclusive) and pred - target = 0 where |d| has gradient sign(0) = 0."""
    pred = torch.rand(1, 3, 6, 7, dtype=torch.float64)
    target = pred.clone()
    target[0, :, 0, :] += 0.25  # row 0 differs, the rest is identical
    grad_output = torch.randn(1, 1, 6, 7, dtype=torch.float64)
    native = gradients(ops.photometric_error, pred, target, grad_output)
    expected = gradients(reference.photometric_error, pred, target, grad_output)
    for got, want in zip(native, expected):
        assert_close(got, want, torch.float64, relative_to=want)
    assert float(native[1][0, :, 4:].abs().max()) < 1e-6  # rows far from row 0: no signal


def test_opcheck_backward():
    pred, target = image_pair((1, 2, 4, 6), torch.float64)
    grad = torch.randn(1, 1, 4, 6, dtype=torch.float64)
    for output_mask in ([True, True], [True, False], [False, True]):
        arguments = (grad, pred, target, 0.85, output_mask)
        torch.library.opcheck(torch.ops.asanet._photometric_error_backward.default, arguments)


def test_deterministic_across_runs_and_thread_counts():
    # 3 images of 40 rows at 640 columns: the parallel split falls inside an image.
    pred, target = image_pair((3, 3, 40, 640), torch.float32, seed=5)
    grad_output = torch.randn(3, 1, 40, 640, generator=torch.Generator().manual_seed(6))
    results = results_for_thread_counts(lambda: gradients(ops.photometric_error, pred, target, grad_output))
    assert_all_bitwise_equal(results)


@pytest.mark.reference
def test_non_finite_inputs_propagate_as_nan():
    pred, target = image_pair((2, 3, 6, 20), torch.float32)
    pred[1, 2, 3, 7] = float("nan")
    target[0, 0, 5, 19] = float("-inf")
    native, expected = ops.photometric_error(pred, target), reference.photometric_error(pred, target)
    assert torch.equal(torch.isnan(native), torch.isnan(expected))
    assert bool(torch.isnan(native[1, 0, 2:5, 6:9]).all()) and bool(torch.isnan(native[0, 0, 4:, 18:]).all())
    finite = torch.isfinite(expected)
    assert int(finite.sum()) == native.numel() - 9 - 4
    exact = reference.photometric_error(pred.double(), target.double())
    assert_close(native[finite], expected[finite], torch.float32, exact=exact[finite])
    pred.requires_grad_()
    grad_pred, = torch.autograd.grad(ops.photometric_error(pred, target).sum(), pred)
    assert bool(torch.isnan(grad_pred[1]).any()) and bool(torch.isfinite(grad_pred[0, :, :3]).all())


@pytest.mark.parametrize(
    "pred, target, alpha, error, match",
    [
        (torch.rand(3, 4, 5), torch.rand(3, 4, 5), 0.85, ValueError, "pred must have 4 dimensions"),
        (torch.rand(1, 3, 4, 5), torch.rand(1, 3, 5, 5), 0.85, ValueError, "target must have shape"),
        (torch.rand(2, 3, 4, 5), torch.rand(1, 3, 4, 5), 0.85, ValueError, "target must have shape"),
        (torch.ones(1, 3, 4, 5, dtype=torch.int32), torch.rand(1, 3, 4, 5), 0.85, TypeError, "pred must be float32"),
        (torch.rand(1, 3, 4, 5), torch.rand(1, 3, 4, 5).half(), 0.85, TypeError, "target must be float32"),
        (torch.rand(1, 3, 4, 5, dtype=torch.float64), torch.rand(1, 3, 4, 5), 0.85, TypeError, "target has dtype"),
        (torch.rand(1, 0, 4, 5), torch.rand(1, 0, 4, 5), 0.85, ValueError, "pred must not be empty"),
        (torch.rand(1, 3, 1, 9), torch.rand(1, 3, 1, 9), 0.85, ValueError, "pred must be at least 2x2"),
        (torch.rand(1, 3, 4, 5), torch.rand(1, 3, 4, 5), 1.5, ValueError,
         r"alpha must be a finite number in \[0, 1\], got 1.5"),
        (torch.rand(1, 3, 4, 5), torch.rand(1, 3, 4, 5), float("nan"), ValueError, "alpha must be a finite number in"),
        (torch.rand(1, 3, 4, 5), "image", 0.85, TypeError, "target must be a torch.Tensor"),
    ],
)
def test_bad_input_raises(pred, target, alpha, error, match):
    with pytest.raises(error, match=match):
        ops.photometric_error(pred, target, alpha)


def test_direct_op_call_rejects_bad_input():
    image = torch.rand(1, 3, 4, 5)
    with pytest.raises(ValueError, match="asanet.photometric_error: alpha must be a finite number in"):
        torch.ops.asanet.photometric_error(image, image, -0.5)
    with pytest.raises(ValueError, match="asanet.photometric_error: pred must be at least 2x2"):
        torch.ops.asanet.photometric_error(image[:, :, :1], image[:, :, :1], 0.85)
    with pytest.raises(ValueError, match="asanet._photometric_error_backward: grad must have shape"):
        torch.ops.asanet._photometric_error_backward(torch.rand(1, 3, 4, 5), image, image, 0.85, [True, True])


@pytest.mark.reference
def test_gradient_of_one_input_only():
    # The backward op skips the gradient nobody asked for; the other one is unchanged.
    pred, target = image_pair((2, 3, 9, 13), torch.float64, seed=7)
    grad_output = torch.randn(2, 1, 9, 13, dtype=torch.float64, generator=torch.Generator().manual_seed(8))
    assert_one_input_gradients_unchanged(ops.photometric_error, pred, target, grad_output)


@pytest.mark.reference
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_channel_slices_are_read_in_place(dtype):
    # Rows stay contiguous in warped[:, :3] and in a batch-strided view: the kernel takes the
    # batch and channel strides instead of copying.
    generator = torch.Generator().manual_seed(11)
    warped = torch.rand(3, 4, 10, 17, dtype=dtype, generator=generator)
    target = torch.rand(6, 3, 10, 17, dtype=dtype, generator=generator)[::2]
    pred = warped[:, :3]
    assert not pred.is_contiguous() and not target.is_contiguous()
    grad_output = torch.randn(3, 1, 10, 17, dtype=dtype, generator=generator)
    native = gradients(ops.photometric_error, pred, target, grad_output)
    expected = reference_gradients(reference.photometric_error, pred.contiguous(), target.contiguous(), grad_output)
    assert_all_close(native, *expected, dtype)


@pytest.mark.reference
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", WIDE_ROW_SHAPES + VECTOR_ROW_SHAPES)
def test_wide_rows_and_rows_of_whole_vectors_match_reference(shape, dtype):
    def native(pred, target):
        return ops.photometric_error(pred, target, 0.85)

    def expected(pred, target):
        return reference.photometric_error(pred, target, 0.85)

    assert_matches_reference_on_wide_rows(native, expected, shape, dtype)


@pytest.mark.reference
def test_non_finite_inputs_propagate_as_nan_on_rows_of_whole_vectors():
    assert_non_finite_border_columns_propagate(ops.photometric_error, reference.photometric_error, channels=3)
