"""Every operator on its sample inputs (op_testing.sample_inputs): the public function against the
pure-PyTorch reference (outputs and gradients, in float32 and float64, on every device), gradcheck
in float64, and opcheck of the registered op."""

import pytest
import torch

from asanet import ops
from asanet.ops import reference
from op_testing import (
    TOLERANCE,
    SampleInput,
    assert_close,
    differentiable_function,
    forward_and_gradients,
    in_float64,
    registered_op_arguments,
    sample_inputs,
    sample_named,
    sample_names,
    threads,
)

OPS = ("inverse_warp", "inverse_warp_geometric", "ssim", "photometric_error", "geometric_error", "auto_select",
       "motion_field_pose")
CASES = [(op, name) for op in OPS for name in sample_names(op)]
#: The samples each op is compiled on: non-contiguous inputs, per-pixel poses, src as parts,
#: every error given.
COMPILE_SAMPLES = [
    ("inverse_warp", "per_pixel-zeros-4x5x6"),
    ("inverse_warp", "per_pixel-zeros-2+1+3x5x6"),
    ("inverse_warp_geometric", "per_pixel-zeros-2+1x5x6"),
    ("ssim", "channels_last-2x3x7x9"),
    ("photometric_error", "channels_last-2x3x7x9"),
    ("geometric_error", "sliced-2x1x7x9"),
    ("auto_select", "pe_rigid+pe_identity+pe_dynamic+ge_rigid+ge_dynamic"),
    ("motion_field_pose", "channels_last-3x4-rotation0.3-1x6x4x19"),
]
IDS = [f"{op}-{name}" for op, name in CASES]


def assert_matches(op, actual, expected, dtype, exact=None):
    """auto_select is exact in every dtype and on every CPU (it selects its inputs and compares
    ``a > eta * b``, a product rounded once: bitwise the same by design); the others agree to the
    tolerance of their dtype, float32 results with the float64 evaluation ``exact``."""
    if op == "auto_select":
        assert (actual is None) == (expected is None)
        if actual is not None:
            assert actual.dtype == expected.dtype and torch.equal(actual, expected)
        return
    # Coordinates behind the camera are huge, and so are the warps' gradients there.
    rtol = TOLERANCE[dtype] if op in ("inverse_warp", "inverse_warp_geometric") else 0.0
    assert_close(actual, expected, dtype, relative_to=expected, rtol=rtol, exact=exact)


def reference_results(op, sample, dtype):
    """The reference's outputs and gradients on ``sample``, and in float32 their float64 evaluation
    on the same inputs (None in float64)."""
    expected = forward_and_gradients(op, getattr(reference, op), sample)
    if dtype != torch.float32:
        return expected, [None] * len(expected)
    return expected, forward_and_gradients(op, getattr(reference, op), in_float64(sample))


@pytest.mark.reference
@pytest.mark.parametrize("op, name", CASES, ids=IDS)
def test_matches_reference(op, name, dtype, device):
    sample = sample_named(op, name, dtype, device)
    native = forward_and_gradients(op, getattr(ops, op), sample)
    expected, exact = reference_results(op, sample, dtype)
    assert len(native) == len(expected)
    for actual, wanted, exactly in zip(native, expected, exact):
        if op == "auto_select" and actual is not None and actual.stride() == (0,) * actual.dim():
            actual = actual.contiguous()  # the CPU's broadcast zero dynamic_mask without pe_dynamic
        assert_matches(op, actual, wanted, dtype, exactly)
        assert actual is None or actual.device.type == device.type


@pytest.mark.parametrize("op, name", [case for case in CASES if sample_named(*case).requires_grad],
                         ids=[i for i, case in zip(IDS, CASES) if sample_named(*case).requires_grad])
def test_gradcheck(op, name, device):
    # gradcheck calls the op a few hundred times on tiny inputs: one thread keeps each call cheap on
    # a loaded machine; test_matches_reference checks the multi-threaded gradients.
    function, inputs = differentiable_function(op, sample_named(op, name, torch.float64, device))
    with threads(1):
        assert torch.autograd.gradcheck(function, inputs)


@pytest.mark.parametrize("op, name", COMPILE_SAMPLES)
def test_torch_compile_matches_eager(op, name):
    """fullgraph tracing through the fake kernels and the registered autograd, on samples of each op
    (aot_eager: inductor adds a C++ compile of its own; test_compile.py runs it on the objective)."""
    torch._dynamo.reset()
    sample = sample_named(op, name, torch.float32)
    function, inputs = differentiable_function(op, sample)

    def loss(*tensors):
        return sum(output.mean() for output in function(*tensors))

    def value_and_gradients(function):
        leaves = [tensor.detach().clone().requires_grad_() for tensor in inputs]
        value = function(*leaves)
        return [value, *torch.autograd.grad(value, leaves)]

    compiled = torch.compile(loss, fullgraph=True, backend="aot_eager")
    for got, want in zip(value_and_gradients(compiled), value_and_gradients(loss)):
        torch.testing.assert_close(got, want, rtol=0, atol=1e-6)


@pytest.mark.parametrize("op, name", CASES, ids=IDS)
def test_opcheck(op, name):
    sample = sample_named(op, name)
    arguments = registered_op_arguments(op, sample.leaves())
    torch.library.opcheck(getattr(torch.ops.asanet, op).default, arguments)


def test_the_samples_reach_the_special_cases():
    """What the kernels must get right is in the samples: pixels out of view and behind the
    source camera (every warp sample), both branches of the dynamic test and of the auto-mask."""
    for sample in sample_inputs("inverse_warp"):
        result = ops.inverse_warp(*sample.args)
        assert result.valid.min() == 0 and result.valid.max() == 1, sample.name
        assert bool((result.z == reference.MIN_SOURCE_Z).any()), sample.name
    for sample in sample_inputs("auto_select"):
        selection = ops.auto_select(*sample.args)
        if sample.args[2] is not None:
            assert 0 < float(selection.dynamic_mask.mean()) < 1, sample.name
        if sample.args[1] is not None:
            assert 0 < float(selection.auto_mask.mean()) < 1, sample.name
    layouts = {sample.name.split("-")[0] for sample in sample_inputs("ssim")}
    assert layouts == {"contiguous", "channels_last", "sliced"}
    for op in OPS:
        patterns = {sample.requires_grad for sample in sample_inputs(op)}
        assert () in patterns and len(patterns) >= 3, op  # opcheck sees grad, no-grad and mixed inputs


def fails_float32_comparison(op, sample, results) -> bool:
    """Whether ``results`` (all outputs and gradients on the float32 ``sample``) fail test_matches_reference's check."""
    expected, exact = reference_results(op, sample, torch.float32)
    try:
        for actual, wanted, exactly in zip(results, expected, exact):
            assert_matches(op, actual, wanted, torch.float32, exactly)
    except AssertionError:
        return True
    return False


@pytest.mark.parametrize("op", [op for op in OPS if op != "auto_select"])
def test_the_float32_comparison_fails_a_kernel_of_half_precision(op):
    """A kernel that keeps a value in bfloat16 (3 significant digits, its results rounded so
    here) fails on every sample: the bound is float32's rounding, not that of less precision."""
    for sample in sample_inputs(op, torch.float32):
        native = forward_and_gradients(op, getattr(ops, op), sample)
        halved = [None if r is None else r.to(torch.bfloat16).to(r.dtype) for r in native]
        assert fails_float32_comparison(op, sample, halved), sample.name


def test_the_float32_comparison_fails_small_bugs(monkeypatch):
    """Bugs as small as such bugs come fail on every sample they touch: the principal point
    1/1000 pixel off, alpha 1e-4 off, SSIM's C2 1 % off (the reference's float32 run with the bug
    stands in for the kernel)."""
    for sample in sample_inputs("inverse_warp", torch.float32):
        src, depth, K, pose, padding_mode = sample.args
        shifted = K + torch.tensor([[0, 0, 1e-3], [0, 0, 0], [0, 0, 0]])
        wrong = SampleInput(sample.name, (src, depth, shifted, pose, padding_mode), sample.requires_grad)
        assert fails_float32_comparison("inverse_warp", sample, forward_and_gradients(
            "inverse_warp", reference.inverse_warp, wrong)), sample.name
    for sample in sample_inputs("photometric_error", torch.float32):
        pred, target, alpha = sample.args
        wrong = SampleInput(sample.name, (pred, target, alpha + 1e-4), sample.requires_grad)
        assert fails_float32_comparison("photometric_error", sample, forward_and_gradients(
            "photometric_error", reference.photometric_error, wrong)), sample.name
    touched = [("ssim", sample) for sample in sample_inputs("ssim", torch.float32)] + [
        ("photometric_error", sample) for sample in sample_inputs("photometric_error", torch.float32)
        if sample.args[2] > 0]  # alpha = 0 leaves SSIM out
    with monkeypatch.context() as patch:
        patch.setattr(reference, "SSIM_C2", reference.SSIM_C2 * 1.01)
        wrong_results = [forward_and_gradients(op, getattr(reference, op), sample) for op, sample in touched]
    for (op, sample), results in zip(touched, wrong_results):
        assert fails_float32_comparison(op, sample, results), sample.name
