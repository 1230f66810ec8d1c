"""asanet.ops.geometric_error: gradients, determinism, bad input (docs/operators.md, geometric_error).

The kernel against the reference on the sample inputs: test_op_samples.py."""

import pytest
import torch

from asanet import ops
from asanet.ops import reference
from op_testing import assert_all_bitwise_equal, assert_close, depth_pair, gradients, results_for_thread_counts


def test_value_and_gradient_by_hand():
    z = torch.tensor([3.0, 1.0, 2.0], dtype=torch.float64).view(1, 1, 1, 3).requires_grad_()
    sampled = torch.tensor([1.0, 3.0, 2.0], dtype=torch.float64).view(1, 1, 1, 3).requires_grad_()
    error = ops.geometric_error(z, sampled)
    assert error.flatten().tolist() == [0.5, 0.5, 0.0]
    error.sum().backward()
    # d/dz |z-D|/(z+D) = (sgn - e)/(z+D): (1 - 0.5)/4, (-1 - 0.5)/4, (0 - 0)/4 (sgn 0 = 0, as torch.abs).
    assert z.grad.flatten().tolist() == [0.125, -0.375, 0.0]
    assert sampled.grad.flatten().tolist() == [-0.375, 0.125, 0.0]


def test_opcheck_backward():
    z, sampled = depth_pair((1, 1, 4, 6), torch.float64)
    grad = torch.randn(1, 1, 4, 6, dtype=torch.float64)
    for output_mask in ([True, True], [True, False], [False, True], [False, False]):
        torch.library.opcheck(torch.ops.asanet._geometric_error_backward.default, (grad, z, sampled, output_mask))


def test_deterministic_across_runs_and_thread_counts():
    z, sampled = depth_pair((3, 1, 40, 640), torch.float32, "sliced", seed=5)
    grad_output = torch.randn(3, 1, 40, 640, generator=torch.Generator().manual_seed(6))
    assert_all_bitwise_equal(results_for_thread_counts(lambda: gradients(ops.geometric_error, z, sampled, grad_output)))


@pytest.mark.reference
def test_non_finite_inputs_propagate_as_nan():
    z, sampled = depth_pair((2, 1, 6, 20), torch.float32)
    z[1, 0, 3, 7] = float("nan")
    sampled[0, 0, 5, 19] = float("inf")
    native, expected = ops.geometric_error(z, sampled), reference.geometric_error(z, sampled)
    assert torch.equal(torch.isnan(native), torch.isnan(expected))
    assert int(torch.isnan(native).sum()) == 2
    finite = torch.isfinite(expected)
    exact = reference.geometric_error(z.double(), sampled.double())
    assert_close(native[finite], expected[finite], torch.float32, exact=exact[finite])


@pytest.mark.parametrize(
    "z, sampled, error, match",
    [
        (torch.rand(3, 4, 5), torch.rand(3, 4, 5), ValueError, "z must have 4 dimensions"),
        (torch.rand(1, 2, 4, 5), torch.rand(1, 2, 4, 5), ValueError, r"z must have shape \(\*, 1, \*, \*\)"),
        (torch.rand(1, 1, 4, 5), torch.rand(1, 1, 5, 5), ValueError, "interpolated_depth must have shape"),
        (torch.rand(2, 1, 4, 5), torch.rand(1, 1, 4, 5), ValueError, "interpolated_depth must have shape"),
        (torch.ones(1, 1, 4, 5, dtype=torch.int32), torch.rand(1, 1, 4, 5), TypeError, "z must be float32"),
        (torch.rand(1, 1, 4, 5), torch.rand(1, 1, 4, 5).half(), TypeError, "interpolated_depth must be float32"),
        (torch.rand(1, 1, 4, 5, dtype=torch.float64), torch.rand(1, 1, 4, 5), TypeError,
         "interpolated_depth has dtype"),
        (torch.rand(0, 1, 4, 5), torch.rand(0, 1, 4, 5), ValueError, "z must not be empty"),
        (torch.rand(1, 1, 4, 5), torch.rand(1, 1, 4, 5, device="meta"), ValueError, "interpolated_depth is on meta"),
        (torch.rand(1, 1, 4, 5), [1.0], TypeError, "interpolated_depth must be a torch.Tensor"),
    ],
)
def test_bad_input_raises(z, sampled, error, match):
    with pytest.raises(error, match=match):
        ops.geometric_error(z, sampled)
