"""Helpers shared by the operator tests: random inputs, one ``sample_inputs`` per operator (which
feeds the reference, gradcheck and opcheck tests of every operator alike), comparisons and thread
counts.

Imported by name (``from op_testing import ...``): keep the module name unique among the tests.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import torch

from asanet import ops
from asanet.ops import reference

#: Agreement with the pure-PyTorch references (:func:`assert_close`): a float64 result against the
#: float64 reference; a float32 result against the reference evaluated in float64 on the same
#: inputs. 1e-5 is 84 float32 ulps of 1: a few ulps of rounding in each of the 10-30 steps of
#: arithmetic between the inputs and an output (SSIM's 3x3 window sums, its quotient), and
#: nothing a kernel that is wrong (a constant, a border, a half-precision sum) stays within.
TOLERANCE = {torch.float32: 1e-5, torch.float64: 1e-10}

# 2x2 and 3-wide images exercise every reflection border case; odd and wider sizes leave vector
# tails; 41 columns span several vector chunks.
IMAGE_SHAPES = [(1, 1, 2, 2), (2, 3, 7, 9), (1, 4, 3, 33), (2, 1, 12, 41), (1, 3, 2, 17), (1, 2, 5, 3)]
IMAGE_LAYOUTS = ("contiguous", "channels_last", "sliced")

#: Which inputs are given to auto_select, in the order (pe_rigid, pe_identity, pe_dynamic,
#: ge_rigid, ge_dynamic): every combination the rule allows.
AUTO_SELECT_COMBINATIONS = [
    (1, 0, 0, 0, 0),
    (1, 1, 0, 0, 0),
    (1, 1, 0, 1, 0),
    (1, 1, 1, 0, 0),
    (1, 1, 1, 1, 1),
    (1, 0, 1, 1, 1),
    (1, 0, 1, 0, 0),
]


# -- random inputs -------------------------------------------------------------------------------


def rotation_from_axis_angle(axis_angle: torch.Tensor) -> torch.Tensor:
    """``(..., 3)`` axis-angle -> ``(..., 3, 3)`` rotation via the matrix exponential (not asanet's)."""
    zero = torch.zeros_like(axis_angle[..., 0])
    rx, ry, rz = axis_angle.unbind(-1)
    skew = torch.stack([zero, -rz, ry, rz, zero, -rx, -ry, rx, zero], dim=-1)
    return torch.linalg.matrix_exp(skew.reshape(*axis_angle.shape[:-1], 3, 3))


def random_pose(batch_shape, dtype, rotation_scale=0.05, translation_scale=0.2, generator=None) -> torch.Tensor:
    """Random ``(*batch_shape, 3, 4)`` rigid transforms."""
    axis_angle = torch.randn(*batch_shape, 3, dtype=dtype, generator=generator) * rotation_scale
    translation = torch.randn(*batch_shape, 3, 1, dtype=dtype, generator=generator) * translation_scale
    return torch.cat([rotation_from_axis_angle(axis_angle), translation], dim=-1)


def intrinsics(height, width, dtype) -> torch.Tensor:
    """A plausible ``(3, 3)`` pinhole K for an ``H x W`` image (non-integer centre)."""
    return torch.tensor(
        [[0.58 * width, 0.0, 0.5 * width - 0.37], [0.0, 1.92 * height, 0.5 * height - 0.21], [0.0, 0.0, 1.0]],
        dtype=dtype,
    )


def warp_inputs(dtype, pose_kind="global", batch=2, channels=3, height=7, width=9, seed=0):
    """Random ``(src, depth, K, src_T_tgt)`` with some points out of view and some behind the source camera.

    ``pose_kind``: ``"global"`` (B, 3, 4), ``"homogeneous"`` (B, 4, 4), ``"per_pixel"``
    (B, H, W, 3, 4) or ``"per_pixel_homogeneous"`` (B, H, W, 4, 4).
    """
    generator = torch.Generator().manual_seed(seed)
    src = torch.rand(batch, channels, height, width, dtype=dtype, generator=generator)
    depth = 1 + 5 * torch.rand(batch, 1, height, width, dtype=dtype, generator=generator)
    K = intrinsics(height, width, dtype)
    pose = random_pose((batch,), dtype, rotation_scale=0.1, translation_scale=0.5, generator=generator)
    # Batch element 1 moves 3 m forward: the near points end up behind the source camera.
    pose[1, 2, 3] = -3.0
    if pose_kind == "homogeneous":
        bottom = torch.tensor([0, 0, 0, 1], dtype=dtype).expand(batch, 1, 4)
        pose = torch.cat([pose, bottom], dim=1)
    elif pose_kind in ("per_pixel", "per_pixel_homogeneous"):
        jitter = random_pose(
            (batch, height, width), dtype, rotation_scale=0.02, translation_scale=0.05, generator=generator
        )
        jitter_4x4 = torch.cat([jitter, torch.tensor([0, 0, 0, 1], dtype=dtype).expand(batch, height, width, 1, 4)], -2)
        pose_4x4 = torch.cat([pose, torch.tensor([0, 0, 0, 1], dtype=dtype).expand(batch, 1, 4)], 1)
        pose = jitter_4x4 @ pose_4x4[:, None, None]
        pose = pose if pose_kind == "per_pixel_homogeneous" else pose[..., :3, :]
    return src, depth, K, pose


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


def motion_field_inputs(dtype, shape, rotation_scale, layout="contiguous", homogeneous=False, seed=0):
    """A motion-field residual ``(B, 6, H, W)`` (rotation vectors of about ``rotation_scale``
    radians, translations of about 0.3 m) in ``layout``, and a ``(B, 3, 4)`` / ``(B, 4, 4)`` ego-motion."""
    generator = torch.Generator().manual_seed(seed)
    batch, _, height, width = shape
    scales = torch.tensor([rotation_scale] * 3 + [0.3] * 3, dtype=dtype).view(1, 6, 1, 1)
    if layout == "channels_last":
        residual = torch.randn(batch, height, width, 6, dtype=dtype, generator=generator).permute(0, 3, 1, 2) * scales
        residual = residual.contiguous(memory_format=torch.channels_last)
    elif layout == "sliced":
        big = torch.randn(batch, 7, height, 2 * width + 1, dtype=dtype, generator=generator)
        big[:, 1:] *= scales
        residual = big[:, 1:, :, 1::2]  # strided, offset storage
    else:
        residual = torch.randn(shape, dtype=dtype, generator=generator) * scales
    pose = random_pose((batch,), dtype, rotation_scale=0.1, translation_scale=0.5, generator=generator)
    if homogeneous:
        pose = torch.cat([pose, torch.tensor([0, 0, 0, 1], dtype=dtype).expand(batch, 1, 4)], dim=1)
    return residual, pose


def error_inputs(dtype, present, shape=(2, 2, 5, 7), seed=0):
    """auto_select's five inputs (None where ``present`` is 0); the dynamic test fires on about half."""
    generator = torch.Generator().manual_seed(seed)
    tensors = [torch.rand(shape, dtype=dtype, generator=generator) if flag else None for flag in present]
    # Half of the pixels are better explained by the motion field: the dynamic test must fire.
    if tensors[2] is not None:
        tensors[2] = tensors[2] * torch.where(torch.rand(shape, generator=generator) < 0.5, 0.3, 1.5).to(dtype)
    if tensors[4] is not None:
        tensors[4] = tensors[4] * torch.where(torch.rand(shape, generator=generator) < 0.5, 0.3, 1.5).to(dtype)
    return tensors


# -- one sample_inputs per operator ------------------------------------------------------------


@dataclass(frozen=True)
class SampleInput:
    """One call of an operator's public function: ``ops.<op>(*args)``.

    ``requires_grad`` lists the positions of the tensors that get gradients: an argument's index,
    or ``(index, part)`` for a part of a sequence argument (inverse_warp's ``src``). The reference
    test compares those gradients, gradcheck differentiates them, opcheck sees them requiring grad
    (a mix of grad and no-grad inputs across the samples).
    """

    name: str
    args: tuple
    requires_grad: tuple = ()
    details: dict = field(default_factory=dict)

    def __str__(self) -> str:
        return self.name

    def leaves(self) -> tuple:
        """The arguments, with fresh leaves requiring grad at the positions of ``requires_grad``."""

        def leaf(tensor, position):
            return tensor.detach().clone().requires_grad_() if position in self.requires_grad else tensor

        return tuple(
            tuple(leaf(part, (index, p)) for p, part in enumerate(arg)) if isinstance(arg, tuple) else leaf(arg, index)
            for index, arg in enumerate(self.args)
        )


def at_position(arguments: Sequence, position):
    """The tensor at ``position`` (an index, or ``(index, part)``) of a sample's arguments."""
    return arguments[position] if isinstance(position, int) else arguments[position[0]][position[1]]


def replaced_at(arguments: Sequence, positions: Sequence, tensors: Sequence) -> tuple:
    """``arguments`` with ``tensors`` at ``positions`` (see :class:`SampleInput`)."""
    arguments = [list(arg) if isinstance(arg, tuple) else arg for arg in arguments]
    for position, tensor in zip(positions, tensors):
        if isinstance(position, int):
            arguments[position] = tensor
        else:
            arguments[position[0]][position[1]] = tensor
    return tuple(tuple(arg) if isinstance(arg, list) else arg for arg in arguments)


def sample_inputs(op: str, dtype: torch.dtype = torch.float64, device="cpu") -> list[SampleInput]:
    """The sample calls of ``op`` (``"inverse_warp"``, ``"inverse_warp_geometric"``, ``"ssim"``,
    ``"photometric_error"``, ``"geometric_error"``, ``"auto_select"``, ``"motion_field_pose"``), in
    ``dtype`` on ``device``.

    Small inputs (so gradcheck stays fast) that together reach the kernels' special cases: image
    borders, vector tails, non-contiguous layouts, channel slices, points behind the camera and
    out of view, every pose layout and padding mode, every combination of auto_select's inputs.
    """

    def on_device(*tensors):
        return tuple(None if tensor is None else tensor.to(device) for tensor in tensors)

    samples = []
    if op == "inverse_warp":
        cases = [  # pose kind, padding, channels, height, width, inputs with gradients (src 0, depth 1, pose 3)
            ("global", "border", 2, 5, 6, (0, 1, 3)),
            ("homogeneous", "zeros", 3, 5, 6, (1, 3)),
            ("per_pixel", "zeros", 4, 5, 6, (0, 3)),
            ("per_pixel_homogeneous", "border", 1, 5, 6, (0, 1, 3)),
            ("global", "zeros", 3, 7, 9, (0, 1, 3)),
            ("per_pixel", "border", 3, 7, 9, ()),
        ]
        # src as a sequence of parts (channel counts), with gradients for some parts ((0, part)):
        # the training step's (image, source depth) with only the depth's, three parts with the
        # middle one's gradient not asked for, and parts none of which needs one.
        cases += [
            ("global", "border", (3, 1), 5, 6, ((0, 1), 1, 3)),
            ("per_pixel", "zeros", (2, 1, 3), 5, 6, ((0, 0), (0, 2), 3)),
            ("homogeneous", "zeros", (1, 4), 7, 9, (1, 3)),
        ]
        for pose_kind, padding_mode, channels, height, width, requires_grad in cases:
            parts = channels if isinstance(channels, tuple) else (channels,)
            inputs = warp_inputs(dtype, pose_kind, channels=sum(parts), height=height, width=width)
            src, depth, K, pose = on_device(*inputs)
            if isinstance(channels, tuple):
                src = tuple(src.split(parts, dim=1))
            name = f"{pose_kind}-{padding_mode}-{'+'.join(map(str, parts))}x{height}x{width}"
            samples.append(SampleInput(name, (src, depth, K, pose, padding_mode), requires_grad))
    elif op == "inverse_warp_geometric":
        cases = [  # as inverse_warp's, src's parts ending in the source depth (a tensor: the depth alone)
            ("global", "border", (3, 1), 5, 6, ((0, 1), 1, 3)),  # the training step's
            ("per_pixel", "zeros", (2, 1), 5, 6, ((0, 0), (0, 1), 3)),
            ("homogeneous", "zeros", 1, 7, 9, (0, 1, 3)),
            ("per_pixel_homogeneous", "border", (3, 1), 7, 9, ()),
            ("global", "zeros", (4, 1), 7, 9, (1, 3)),
        ]
        for index, (pose_kind, padding_mode, channels, height, width, requires_grad) in enumerate(cases):
            parts = channels if isinstance(channels, tuple) else (channels,)
            src, depth, K, pose = warp_inputs(dtype, pose_kind, channels=sum(parts), height=height, width=width)
            generator = torch.Generator().manual_seed(index)
            source_depth = 1 + 5 * torch.rand(src[:, :1].shape, dtype=dtype, generator=generator)
            src = torch.cat([src[:, : sum(parts) - 1], source_depth], 1)
            src, depth, K, pose = on_device(src, depth, K, pose)
            if isinstance(channels, tuple):
                src = tuple(src.split(parts, dim=1))
            name = f"{pose_kind}-{padding_mode}-{'+'.join(map(str, parts))}x{height}x{width}"
            samples.append(SampleInput(name, (src, depth, K, pose, padding_mode), requires_grad))
    elif op in ("ssim", "photometric_error"):
        grad_patterns = [(0, 1), (0,), (1,)]
        for index, (shape, layout) in enumerate((s, layout) for s in IMAGE_SHAPES for layout in IMAGE_LAYOUTS):
            first, second = on_device(*image_pair(shape, dtype, layout, seed=index))
            arguments = (first, second) if op == "ssim" else (first, second, 0.85)
            name = f"{layout}-{'x'.join(map(str, shape))}"
            samples.append(SampleInput(name, arguments, grad_patterns[index % 3]))
        if op == "photometric_error":
            for alpha, requires_grad in ((0.0, (0, 1)), (0.3, (0,)), (1.0, (0, 1))):
                pred, target = on_device(*image_pair((2, 3, 9, 21), dtype, "sliced", seed=7))
                samples.append(SampleInput(f"alpha{alpha}-sliced-2x3x9x21", (pred, target, alpha), requires_grad))
        samples[-1] = SampleInput(samples[-1].name + "-no-grad", samples[-1].args, ())
    elif op == "geometric_error":
        shapes = [(1, 1, 1, 1), (2, 1, 7, 9), (1, 1, 3, 33), (3, 1, 12, 41)]
        grad_patterns = [(0, 1), (1,), (0,), ()]
        layouts = ("contiguous", "sliced", "transposed")
        for index, (shape, layout) in enumerate((s, layout) for s in shapes for layout in layouts):
            z, sampled = on_device(*depth_pair(shape, dtype, layout, seed=index))
            samples.append(SampleInput(f"{layout}-{'x'.join(map(str, shape))}", (z, sampled), grad_patterns[index % 4]))
    elif op == "motion_field_pose":
        cases = [  # shape, rotation scale (rad), layout, 4x4 ego-motion, inputs with gradients
            ((1, 6, 1, 1), 0.0, "contiguous", False, (0, 1)),  # a zero residual: T itself
            ((2, 6, 3, 5), 1e-4, "contiguous", True, (0, 1)),  # all below the Taylor threshold
            ((1, 6, 4, 19), 0.3, "channels_last", False, (0,)),  # vector tails
            ((2, 6, 2, 9), 2.0, "sliced", True, (1,)),  # beyond π too
            ((1, 6, 5, 7), 0.05, "contiguous", False, ()),
        ]
        for index, (shape, scale, layout, homogeneous, requires_grad) in enumerate(cases):
            residual, pose = on_device(*motion_field_inputs(dtype, shape, scale, layout, homogeneous, seed=index))
            name = f"{layout}-{'4x4' if homogeneous else '3x4'}-rotation{scale}-{'x'.join(map(str, shape))}"
            samples.append(SampleInput(name, (residual, pose), requires_grad))
    elif op == "auto_select":
        for index, present in enumerate(AUTO_SELECT_COMBINATIONS):
            inputs = on_device(*error_inputs(dtype, present, seed=index))
            # Every given error but the identity error (which carries no gradient) gets one.
            requires_grad = tuple(i for i, flag in enumerate(present) if flag and i != 1)
            name = "+".join(n for n, flag in zip(AUTO_SELECT_INPUTS, present) if flag)
            samples.append(SampleInput(name, (*inputs, 1.2), requires_grad, {"present": present}))
        pe_rigid, pe_identity = on_device(*error_inputs(dtype, (1, 1, 0, 0, 0), shape=(1, 3, 4, 5), seed=9)[:2])
        arguments = (pe_rigid, pe_identity, None, None, None, 1.2)
        samples.append(SampleInput("pe_rigid+pe_identity-3-sources-no-grad", arguments))
    else:
        raise ValueError(f"unknown operator {op!r}")
    return samples


AUTO_SELECT_INPUTS = ("pe_rigid", "pe_identity", "pe_dynamic", "ge_rigid", "ge_dynamic")


def in_float64(sample: SampleInput) -> SampleInput:
    """``sample`` with its tensors in float64, the same values: the exact evaluation of a float32 sample."""

    def widened(argument):
        if isinstance(argument, tuple):
            return tuple(widened(part) for part in argument)
        return argument.double() if isinstance(argument, torch.Tensor) else argument

    return SampleInput(sample.name, widened(sample.args), sample.requires_grad, sample.details)


def sample_names(op: str) -> list[str]:
    """The names of ``op``'s samples, for ``pytest.mark.parametrize``."""
    return [sample.name for sample in sample_inputs(op)]


def sample_named(op: str, name: str, dtype: torch.dtype = torch.float64, device="cpu") -> SampleInput:
    """The sample of ``op`` called ``name``, in ``dtype`` on ``device``."""
    (sample,) = [sample for sample in sample_inputs(op, dtype, device) if sample.name == name]
    return sample


def reference_arguments(op: str, args: tuple) -> tuple:
    """The arguments of the pure-PyTorch reference, which (unlike the public function) takes only the 3x4 poses."""
    if op in ("inverse_warp", "inverse_warp_geometric"):
        src, depth, K, pose, padding_mode = args
        return src, depth, K, pose[..., :3, :], padding_mode
    if op == "motion_field_pose":
        residual, pose = args
        return residual, pose[:, :3, :]
    return args


def registered_op_arguments(op: str, args: tuple) -> tuple:
    """The arguments of ``torch.ops.asanet.<op>``, as the public function hands them over."""
    if op in ("inverse_warp", "inverse_warp_geometric"):
        src, depth, K, pose, padding_mode = args
        parts = list(src) if isinstance(src, tuple) else [src]
        K = K.expand(depth.shape[0], 3, 3) if K.dim() == 2 else K
        return parts, depth, K, pose[..., :3, :], padding_mode
    if op == "auto_select":
        *errors, eta = args
        identity = errors[1].detach() if errors[1] is not None else None
        return (errors[0], identity, *errors[2:], eta)
    return args


def differentiable_outputs(op: str, result) -> list[torch.Tensor]:
    """The outputs that carry gradients (the warp's coordinates scaled down: behind the camera they are huge)."""
    if op == "inverse_warp":
        warped = list(result.warped) if isinstance(result.warped, tuple) else [result.warped]
        return [*warped, result.coords * 1e-3, result.z]
    if op == "inverse_warp_geometric":
        warped = list(result.warped) if isinstance(result.warped, tuple) else [result.warped]
        return [*warped, result.geometric_error]
    if op == "auto_select":
        return [output for output in (result.pe, result.ge) if output is not None]
    return [result]


def all_outputs(result) -> list[Optional[torch.Tensor]]:
    """Every output, the parts of a tuple output (inverse_warp's ``warped``) one by one."""
    outputs = list(result) if isinstance(result, tuple) else [result]
    return [part for output in outputs for part in (output if isinstance(output, tuple) else (output,))]


def forward_and_gradients(op: str, function: Callable, sample: SampleInput, seed: int = 1) -> list:
    """All outputs of ``function(*sample args)`` and the gradients of a fixed random weighting of its
    differentiable outputs with respect to the inputs that require grad."""
    leaves = sample.leaves()
    arguments = reference_arguments(op, leaves) if function is getattr(reference, op) else leaves
    result = function(*arguments)
    outputs = [None if output is None else output.detach() for output in all_outputs(result)]
    inputs = [at_position(leaves, position) for position in sample.requires_grad]
    if not inputs:
        return outputs
    generator = torch.Generator().manual_seed(seed)
    differentiable = differentiable_outputs(op, result)
    # Drawn in float32 whatever the dtype, so that the float64 evaluation of a float32 sample
    # weighs its outputs alike (randn draws other numbers in float64).
    weights = [torch.randn(output.shape, generator=generator).to(output) for output in differentiable]
    loss = sum((output * weight).sum() for output, weight in zip(differentiable, weights))
    gradients = torch.autograd.grad(loss, inputs, allow_unused=True)
    return outputs + [
        torch.zeros_like(leaf) if gradient is None else gradient for leaf, gradient in zip(inputs, gradients)
    ]


def differentiable_function(op: str, sample: SampleInput) -> tuple[Callable, tuple]:
    """``ops.<op>`` as a function of the sample's inputs that require grad (for gradcheck), and those inputs."""
    leaves = sample.leaves()

    def function(*differentiable):
        arguments = replaced_at(leaves, sample.requires_grad, differentiable)
        return tuple(differentiable_outputs(op, getattr(ops, op)(*arguments)))

    return function, tuple(at_position(leaves, position) for position in sample.requires_grad)


@contextlib.contextmanager
def threads(count: int):
    """Runs the block with ``count`` threads, restoring the count afterwards."""
    previous = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


# -- comparisons ---------------------------------------------------------------------------------


def assert_close(actual, expected, dtype, relative_to=None, rtol=0.0, exact=None):
    """``actual`` against the reference's result ``expected``: within ``TOLERANCE[dtype]`` times the
    largest magnitude of ``relative_to`` (at least 1; gradients), plus ``rtol`` of each entry.

    A float32 result is held to ``exact``, the reference evaluated in float64 on the same inputs,
    not to the float32 reference: two float32 evaluations of one formula round differently on CPUs
    of other vector widths (AVX-512, AVX2, none: ATen's kernels and asanet's builds; sums in another
    order, fused multiply-adds or not), while the float64 one is the same on all of them to 1e-16.
    Beyond the tolerance, the result may be off by as much as the float32 reference is at worst on
    this tensor (``max |expected - exact|``): what float32 can promise for these inputs. That is a
    few ulps where the formula is well conditioned, a thousandfold more where inverse_warp divides
    by ``z`` at its 1e-3 clamp behind the camera.
    """
    if dtype == torch.float32 and exact is None:
        raise TypeError("a float32 result is compared with exact, the reference evaluated in float64")
    scale = 1.0 if relative_to is None else max(1.0, float(relative_to.abs().max()))
    tolerance = TOLERANCE[dtype] * scale
    if exact is None:
        torch.testing.assert_close(actual, expected, rtol=rtol, atol=tolerance)
        return
    finite = torch.isfinite(exact)
    reference_error = float((expected.double() - exact)[finite].abs().max()) if bool(finite.any()) else 0.0
    torch.testing.assert_close(actual.double(), exact, rtol=rtol, atol=tolerance + reference_error)


def gradients(function, first, second, grad_output):
    """``function(first, second)`` and its gradients with respect to both inputs."""
    first = first.detach().requires_grad_()
    second = second.detach().requires_grad_()
    output = function(first, second)
    grad_first, grad_second = torch.autograd.grad(output, (first, second), grad_output)
    return output.detach(), grad_first, grad_second


def reference_gradients(reference_function, first, second, grad_output) -> tuple[tuple, tuple]:
    """:func:`gradients` of the reference, and for float32 inputs the same evaluated in float64 on
    the same values (``exact`` of :func:`assert_close`; Nones for float64 inputs)."""
    expected = gradients(reference_function, first, second, grad_output)
    if first.dtype != torch.float32:
        return expected, (None,) * len(expected)
    return expected, gradients(reference_function, first.double(), second.double(), grad_output.double())


def assert_all_close(native: Sequence, expected: Sequence, exact: Sequence, dtype) -> None:
    """Outputs and gradients pairwise with :func:`assert_close`, each relative to its own magnitude."""
    assert len(native) == len(expected) == len(exact)
    for got, want, exactly in zip(native, expected, exact):
        assert_close(got, want, dtype, relative_to=want, exact=exactly)


#: (B, C, H, W) of rows wide enough that the SSIM backward runs them in several column strips
#: (csrc/ops/common/ssim_window.h, strip_count: two strips of 265, four of 257-258 columns).
WIDE_ROW_SHAPES = [(2, 3, 5, 530), (1, 2, 4, 1031)]
#: (B, C, H, W) of float rows of a whole number of AVX-512 vectors, whose window sums, forward and
#: backward, are held in registers (ssim_window_avx512.h, rows_in_registers): two vectors (first and last
#: only), three (an interior one), and the training width.
VECTOR_ROW_SHAPES = [(1, 3, 4, 32), (2, 2, 3, 48), (1, 3, 6, 640)]


def assert_matches_reference_on_wide_rows(native_function, reference_function, shape, dtype):
    """Output and both gradients of the kernel against the reference on rows of several strips:
    a wrong halo between strips shows at the seams."""
    first, second = image_pair(shape, dtype, seed=11)
    output_shape = native_function(first, second).shape
    grad_output = torch.randn(output_shape, dtype=dtype, generator=torch.Generator().manual_seed(12))
    native = gradients(native_function, first, second, grad_output)
    assert_all_close(native, *reference_gradients(reference_function, first, second, grad_output), dtype)
    assert_one_input_gradients_unchanged(native_function, first, second, grad_output)


def assert_non_finite_border_columns_propagate(native_function, reference_function, channels):
    """NaN / Inf in the first and last column and inside a row of whole vectors (48 columns: the
    register rows' reflected borders and a vector seam) give NaN where the reference does."""
    first, second = image_pair((1, channels, 5, 48), torch.float32, seed=5)
    first[0, 0, 0, 0] = float("nan")
    first[0, channels - 1, 4, 47] = float("inf")
    second[0, 0, 2, 16] = float("nan")
    native, expected = native_function(first, second), reference_function(first, second)
    assert torch.equal(torch.isnan(native), torch.isnan(expected))
    finite = torch.isfinite(expected)
    exact = reference_function(first.double(), second.double())
    assert_close(native[finite], expected[finite], torch.float32, exact=exact[finite])


def assert_one_input_gradients_unchanged(function, first, second, grad_output):
    """The gradient of one input alone is bitwise the one computed together with the other's."""
    _, both_first, both_second = gradients(function, first, second, grad_output)
    leaf = first.detach().clone().requires_grad_()
    (only_first,) = torch.autograd.grad(function(leaf, second), leaf, grad_output)
    assert torch.equal(only_first, both_first)
    leaf = second.detach().clone().requires_grad_()
    (only_second,) = torch.autograd.grad(function(first, leaf), leaf, grad_output)
    assert torch.equal(only_second, both_second)


def results_for_thread_counts(compute: Callable[[], Sequence[torch.Tensor]], counts=(1, 2, 3, 2, 1)) -> list:
    """Runs ``compute`` once per thread count (restoring the count afterwards). The kernels hand
    their chunks of work to whichever thread asks next (csrc/ops/common/chunk_queue.h); three
    threads on a two-core machine make the chunks each thread takes change from run to run."""
    results = []
    for count in counts:
        with threads(count):
            results.append(list(compute()))
    return results


def assert_all_bitwise_equal(results: list) -> None:
    """Every run's tensors equal the first run's, bit for bit."""
    for other in results[1:]:
        for got, first in zip(other, results[0]):
            assert torch.equal(got, first)
