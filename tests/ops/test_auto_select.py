"""asanet.ops.auto_select: routing of gradients, determinism, bad input (docs/operators.md, auto_select).

The kernel against the reference on the sample inputs: test_op_samples.py."""

import math

import pytest
import torch

from asanet import ops
from asanet.ops import reference
from asanet.ops.auto_select import MAX_SOURCES
from op_testing import AUTO_SELECT_INPUTS, assert_all_bitwise_equal, error_inputs, results_for_thread_counts

NAMES = AUTO_SELECT_INPUTS


def test_ties_go_to_the_lowest_source():
    pe = torch.full((1, 3, 2, 2), 0.5)
    result = ops.auto_select(pe, ge_rigid=pe.clone())
    assert bool((result.pe_index == 0).all()) and bool((result.ge_index == 0).all())


def test_auto_mask_is_strict():
    pe = torch.full((1, 2, 2, 2), 0.5)
    result = ops.auto_select(pe, pe_identity=pe.clone())
    assert bool((result.auto_mask == 0).all()) and bool((result.pe == 0).all())


def test_identity_error_carries_no_gradient():
    pe_rigid, pe_identity = error_inputs(torch.float64, (1, 1, 0, 0, 0))[:2]
    pe_identity.requires_grad_()
    result = ops.auto_select(pe_rigid.requires_grad_(), pe_identity)
    result.pe.sum().backward()
    assert pe_identity.grad is None and pe_rigid.grad is not None


def test_non_contiguous_inputs():
    inputs = error_inputs(torch.float32, (1, 1, 1, 1, 1), shape=(2, 2, 6, 8))
    strided = [t.transpose(2, 3).contiguous().transpose(2, 3) for t in inputs]
    assert not strided[0].is_contiguous()
    for actual, expected in zip(ops.auto_select(*strided), ops.auto_select(*inputs)):
        assert torch.equal(actual, expected)


def test_bitwise_deterministic_across_thread_counts():
    def run():
        inputs = error_inputs(torch.float32, (1, 1, 1, 1, 1), shape=(4, 2, 48, 64))
        leaves = [t.requires_grad_(i != 1) for i, t in enumerate(inputs)]
        result = ops.auto_select(*leaves)
        (result.pe.sum() + result.ge.square().sum()).backward()
        return list(result) + [leaves[i].grad for i in (0, 2, 3, 4)]

    assert_all_bitwise_equal(results_for_thread_counts(run))


@pytest.mark.reference
def test_nan_propagates():
    inputs = error_inputs(torch.float32, (1, 1, 1, 1, 1))
    inputs[0][0, 1, 2, 3] = math.nan
    native = ops.auto_select(*inputs)
    expected = reference.auto_select(*inputs)
    assert torch.equal(native.pe.isnan(), expected.pe.isnan())
    assert torch.equal(native.auto_mask, expected.auto_mask)


@pytest.mark.reference
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_three_sources_with_nans_match_reference(dtype):
    """Vector lanes and the per-pixel remainder (plane 9 x 13 = 117 pixels), NaNs in both, S = 3."""
    inputs = error_inputs(dtype, (1, 1, 1, 1, 1), shape=(2, 3, 9, 13), seed=3)
    for tensor, index in zip(inputs, [(0, 0, 0, 1), (1, 2, 8, 12), (0, 1, 4, 4), (1, 0, 8, 11), (0, 2, 2, 2)]):
        tensor[index] = math.nan

    def run(function):
        leaves = [t.clone().requires_grad_(i != 1) for i, t in enumerate(inputs)]
        result = function(*leaves, eta=1.2)
        weights = torch.linspace(-1, 2, result.pe.numel(), dtype=dtype).view_as(result.pe)
        gradients = torch.autograd.grad((result.pe.nan_to_num() * weights).sum() + result.ge.nan_to_num().sum(),
                                        [leaf for leaf in leaves if leaf.requires_grad])
        return list(result) + list(gradients)

    native, expected = run(ops.auto_select), run(reference.auto_select)
    assert bool(native[0].isnan().any()), "a NaN must reach the selected error"
    assert bool((native[4] == 2).any()) and bool((native[5] == 2).any()), "every source must win somewhere"
    for actual, wanted in zip(native, expected):
        assert actual.dtype == wanted.dtype and torch.equal(actual.nan_to_num(7.0), wanted.nan_to_num(7.0))
        assert torch.equal(actual.isnan(), wanted.isnan())


def good_errors():
    return {name: torch.rand(2, 2, 4, 5) for name in NAMES}


@pytest.mark.parametrize(
    "change, error, pattern",
    [
        (dict(pe_rigid=torch.rand(2, 4, 5)), ValueError, "pe_rigid must have 4 dimensions"),
        (dict(pe_rigid=None), TypeError, "pe_rigid must be a torch.Tensor"),
        (dict(pe_identity=torch.rand(2, 3, 4, 5)), ValueError, r"pe_identity must have shape \(2, 2, 4, 5\)"),
        (dict(pe_dynamic=torch.rand(2, 2, 4, 6)), ValueError, "pe_dynamic must have shape"),
        (dict(ge_rigid=torch.zeros(2, 2, 4, 5, dtype=torch.int32)), TypeError, "ge_rigid must be float32 or float64"),
        (dict(ge_dynamic=torch.rand(2, 2, 4, 5, dtype=torch.float64)), TypeError, "ge_dynamic has dtype torch.float64"),
        (dict(pe_rigid=torch.rand(0, 2, 4, 5)), ValueError, "pe_rigid must not be empty"),
        (dict(ge_rigid=None), ValueError, "ge_dynamic needs ge_rigid and pe_dynamic"),
        (dict(ge_dynamic=None), ValueError, "ge_dynamic must be given"),
        (dict(eta=0.0), ValueError, "eta must be a positive finite number"),
        (dict(eta=math.nan), ValueError, "eta must be a positive finite number"),
        (dict(pe_identity=torch.rand(2, 2, 4, 5, device="meta")), ValueError, "pe_identity is on meta"),
    ],
)
def test_bad_input_is_rejected(change, error, pattern):
    arguments = good_errors()
    arguments.update(change)
    with pytest.raises(error, match=pattern):
        ops.auto_select(**arguments)


def test_opcheck_backward():
    inputs = error_inputs(torch.float64, (1, 1, 1, 1, 1), shape=(2, 2, 3, 4))
    result = torch.ops.asanet.auto_select(*inputs, 1.2)
    route = result[6]
    grad_pe, grad_ge = torch.randn_like(result[0]), torch.randn_like(result[1])
    for output_mask in ([True, True, True, True], [True, False, False, True]):
        torch.library.opcheck(
            torch.ops.asanet.auto_select_backward.default, (grad_pe, grad_ge, route, 2, output_mask)
        )
    # The gradient of a mean: constant per image, expanded.
    mean_gradient = torch.tensor([0.5, -2.0], dtype=torch.float64).view(2, 1, 1, 1).expand_as(grad_pe)
    torch.library.opcheck(
        torch.ops.asanet.auto_select_backward.default,
        (mean_gradient, grad_ge, route, 2, [True, False, True, False]),
    )


def test_gradient_of_a_mean_is_routed_like_a_full_gradient():
    inputs = error_inputs(torch.float32, (1, 1, 1, 1, 1), shape=(2, 2, 5, 7))
    result = torch.ops.asanet.auto_select(*inputs, 1.2)
    route = result[6]
    per_image = torch.tensor([0.25, -3.0]).view(2, 1, 1, 1).expand(route.shape)
    expanded = torch.ops.asanet.auto_select_backward(per_image, per_image, route, 2, [True] * 4)
    full = torch.ops.asanet.auto_select_backward(per_image.contiguous(), per_image.contiguous(), route, 2, [True] * 4)
    for actual, expected in zip(expanded, full):
        assert torch.equal(actual, expected)
    assert all(bool((gradient != 0).any()) for gradient in full)


def test_route_encodes_auto_mask_sources_and_dynamic_choices():
    """route = keep + 2 (2 s_pe + d_pe) + 2^16 (2 s_ge + d_ge), d = 1 where the selected entry is dynamic."""
    inputs = error_inputs(torch.float64, (1, 1, 1, 1, 1), shape=(2, 3, 5, 7))
    pe, ge, auto_mask, dynamic_mask, pe_index, ge_index, route = torch.ops.asanet.auto_select(*inputs, 1.2)
    assert route.dtype == torch.int32 and route.shape == pe.shape
    pe_key, ge_key = (2 * index + dynamic_mask.gather(1, index).long() for index in (pe_index, ge_index))
    expected = auto_mask.long() + 2 * pe_key + (ge_key << 16)
    assert torch.equal(route.long(), expected)
    assert bool(auto_mask.bool().any()) and not bool(auto_mask.bool().all())
    assert bool(dynamic_mask.bool().any()) and not bool(dynamic_mask.bool().all())


def test_without_dynamic_input_the_dynamic_mask_is_a_broadcast_zero():
    pe_rigid, pe_identity = torch.rand(2, 3, 4, 5), torch.rand(2, 3, 4, 5)
    selection = ops.auto_select(pe_rigid, pe_identity)
    assert selection.dynamic_mask.shape == (2, 3, 4, 5) and selection.dynamic_mask.dtype == torch.float32
    assert selection.dynamic_mask.stride() == (0, 0, 0, 0) and not bool(selection.dynamic_mask.any())
    assert torch.equal(selection.dynamic_mask, reference.auto_select(pe_rigid, pe_identity).dynamic_mask)


def test_the_source_limit_of_the_native_kernel_is_checked():
    too_many = torch.rand(1, MAX_SOURCES + 1, 1, 1)
    with pytest.raises(ValueError, match=f"pe_rigid must have at most {MAX_SOURCES} sources"):
        ops.auto_select(too_many)


@pytest.mark.reference
def test_the_last_of_the_most_sources_gets_its_gradients():
    """At S = MAX_SOURCES the selected source fills its bits of the route: gradients still land right."""
    shape = (1, MAX_SOURCES, 1, 2)
    rigid = torch.ones(shape, dtype=torch.float64)
    rigid[:, -1] = 0.5  # the last source wins both minima at both pixels
    dynamic = torch.full(shape, 2.0, dtype=torch.float64)
    dynamic[:, -1, :, 1] = 0.1  # pixel 1: the dynamic entries of the last source are chosen
    inputs = [rigid, torch.full(shape, 3.0, dtype=torch.float64), dynamic, rigid.clone(), dynamic.clone()]

    def run(function):
        leaves = [tensor.clone().requires_grad_(i != 1) for i, tensor in enumerate(inputs)]
        selection = function(*leaves)
        weights = torch.tensor([2.0, -3.0], dtype=torch.float64).view(1, 1, 1, 2)
        gradients = torch.autograd.grad(((selection.pe + 5 * selection.ge) * weights).sum(),
                                        [leaf for leaf in leaves if leaf.requires_grad])
        return selection, gradients

    (native, native_gradients), (expected, expected_gradients) = run(ops.auto_select), run(reference.auto_select)
    assert native.pe_index.flatten().tolist() == [MAX_SOURCES - 1] * 2
    assert native.ge_index.flatten().tolist() == [MAX_SOURCES - 1] * 2
    assert torch.equal(native.pe_index, expected.pe_index) and torch.equal(native.ge_index, expected.ge_index)
    for actual, wanted in zip(native_gradients, expected_gradients):
        assert torch.equal(actual, wanted) and bool((actual != 0).any())
