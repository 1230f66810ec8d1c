"""asanet.ops.geometric_error: kernel vs reference, gradients, determinism, bad input (docs/operators.md, geometric_error)."""

import pytest
import torch

from asanet import ops
from asanet.ops import reference
from op_testing import assert_all_bitwise_equal, assert_close, gradients, results_for_thread_counts

SHAPES = [(1, 1, 1, 1), (2, 1, 7, 9), (1, 1, 3, 33), (3, 1, 12, 41)]


def depth_pair(shape, dtype, layout="contiguous", seed=0):
    """z and a sampled depth in [0.5, 20] metres; "sliced": D' is channel 3 of a 4-channel warp."""
    generator = torch.Generator().manual_seed(seed)
    batch, _, height, width = shape

    def depth(channels=1):
        return 0.5 + 19.5 * torch.rand(batch, channels, height, width, dtype=dtype, generator=generator)

    z = depth()
    if layout == "sliced":
        sampled = depth(4)[:, 3:4]
        assert batch == 1 or not sampled.is_contiguous()
    elif layout == "transposed":  # rows not contiguous: the op copies
        sampled = depth().transpose(2, 3).contiguous().transpose(2, 3)
    else:
        sampled = depth()
    return z, sampled


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("layout", ["contiguous", "sliced", "transposed"])
def test_matches_reference(dtype, shape, layout):
    z, sampled = depth_pair(shape, dtype, layout)
    grad_output = torch.randn(shape, dtype=dtype, generator=torch.Generator().manual_seed(1))
    native = gradients(ops.geometric_error, z, sampled, grad_output)
    expected = gradients(reference.geometric_error, z, sampled, grad_output)
    assert native[0].shape == shape and native[0].is_contiguous()
    for got, want in zip(native, expected):
        assert_close(got, want, dtype, relative_to=want)
    assert float(native[0].min()) >= 0 and float(native[0].max()) < 1


def test_value_and_gradient_by_hand():
    z = torch.tensor([3.0, 1.0, 2.0], dtype=torch.float64).view(1, 1, 1, 3).requires_grad_()
    sampled = torch.tensor([1.0, 3.0, 2.0], dtype=torch.float64).view(1, 1, 1, 3).requires_grad_()
    error = ops.geometric_error(z, sampled)
    assert error.flatten().tolist() == [0.5, 0.5, 0.0]
    error.sum().backward()
    # d/dz |z-D|/(z+D) = (sgn - e)/(z+D): (1 - 0.5)/4, (-1 - 0.5)/4, (0 - 0)/4 (sgn 0 = 0, as torch.abs).
    assert z.grad.flatten().tolist() == [0.125, -0.375, 0.0]
    assert sampled.grad.flatten().tolist() == [-0.375, 0.125, 0.0]


def test_gradcheck():
    z, sampled = depth_pair((2, 1, 3, 5), torch.float64, "sliced", seed=2)
    z.requires_grad_()
    sampled.requires_grad_()
    assert torch.autograd.gradcheck(ops.geometric_error, (z, sampled))
    assert torch.autograd.gradcheck(lambda d: ops.geometric_error(z.detach(), d), (sampled,))
    assert torch.autograd.gradcheck(lambda depth: ops.geometric_error(depth, sampled.detach()), (z,))


@pytest.mark.parametrize("requires_grad", [(True, True), (True, False), (False, True), (False, False)])
def test_opcheck(requires_grad):
    z, sampled = depth_pair((2, 1, 4, 6), torch.float64, "sliced")
    z.requires_grad_(requires_grad[0])
    sampled.requires_grad_(requires_grad[1])
    torch.library.opcheck(torch.ops.asanet.geometric_error.default, (z, sampled))


def test_opcheck_backward():
    z, sampled = depth_pair((1, 1, 4, 6), torch.float64)
    grad = torch.randn(1, 1, 4, 6, dtype=torch.float64)
    for output_mask in ([True, True], [True, False], [False, True], [False, False]):
        torch.library.opcheck(torch.ops.asanet.geometric_error_backward.default, (grad, z, sampled, output_mask))


def test_torch_compile_matches_eager():
    z, sampled = depth_pair((2, 1, 8, 12), torch.float32, "sliced")

    def loss(z, sampled):
        return ops.geometric_error(z, sampled).mean()

    compiled = torch.compile(loss, fullgraph=True, backend="aot_eager")
    eager = gradients(loss, z, sampled, torch.tensor(1.0))
    for got, want in zip(gradients(compiled, z, sampled, torch.tensor(1.0)), eager):
        torch.testing.assert_close(got, want, rtol=0, atol=1e-7)


def test_deterministic_across_runs_and_thread_counts():
    z, sampled = depth_pair((3, 1, 40, 640), torch.float32, "sliced", seed=5)
    grad_output = torch.randn(3, 1, 40, 640, generator=torch.Generator().manual_seed(6))
    assert_all_bitwise_equal(results_for_thread_counts(lambda: gradients(ops.geometric_error, z, sampled, grad_output)))


def test_non_finite_inputs_propagate_as_nan():
    z, sampled = depth_pair((2, 1, 6, 20), torch.float32)
    z[1, 0, 3, 7] = float("nan")
    sampled[0, 0, 5, 19] = float("inf")
    native, expected = ops.geometric_error(z, sampled), reference.geometric_error(z, sampled)
    assert torch.equal(torch.isnan(native), torch.isnan(expected))
    assert int(torch.isnan(native).sum()) == 2
    finite = torch.isfinite(expected)
    assert_close(native[finite], expected[finite], torch.float32)


@pytest.mark.parametrize(
    "z, sampled, error, match",
    [
        (torch.rand(3, 4, 5), torch.rand(3, 4, 5), ValueError, "z must have 4 dimensions"),
        (torch.rand(1, 2, 4, 5), torch.rand(1, 2, 4, 5), ValueError, r"z must have shape \(\*, 1, \*, \*\)"),
        (torch.rand(1, 1, 4, 5), torch.rand(1, 1, 5, 5), ValueError, "interpolated_depth must have shape"),
        (torch.rand(2, 1, 4, 5), torch.rand(1, 1, 4, 5), ValueError, "interpolated_depth must have shape"),
        (torch.ones(1, 1, 4, 5, dtype=torch.int32), torch.rand(1, 1, 4, 5), TypeError, "z must be float32"),
        (torch.rand(1, 1, 4, 5), torch.rand(1, 1, 4, 5).half(), TypeError, "interpolated_depth must be float32"),
        (torch.rand(1, 1, 4, 5, dtype=torch.float64), torch.rand(1, 1, 4, 5), TypeError, "interpolated_depth has dtype"),
        (torch.rand(0, 1, 4, 5), torch.rand(0, 1, 4, 5), ValueError, "z must not be empty"),
        (torch.rand(1, 1, 4, 5), torch.rand(1, 1, 4, 5, device="meta"), ValueError, "interpolated_depth is on meta"),
        (torch.rand(1, 1, 4, 5), [1.0], TypeError, "interpolated_depth must be a torch.Tensor"),
    ],
)
def test_bad_input_raises(z, sampled, error, match):
    with pytest.raises(error, match=match):
        ops.geometric_error(z, sampled)
