"""Hypothesis strategies shared by the property tests: shapes, dtypes, memory layouts, values,
cameras and poses, and the checks of the error contract.

Tensor values come from a seeded ``torch.Generator`` (the seed is drawn by hypothesis), so an
example is cheap to build however large the tensor, and reproducible from its printed seed.
Layouts give the same values in another memory format: contiguous, channels-last, permuted
strides, a strided slice of a larger tensor whose gaps hold NaN (a kernel that reads outside the
view returns NaN), or an expanded (stride 0) dimension.

Imported by name (``from property_strategies import ...``): keep the module name unique among the tests.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Optional, Sequence

import pytest
import torch
from hypothesis import strategies as st

DTYPES = st.sampled_from([torch.float32, torch.float64])

#: Agreement with the pure-PyTorch references (the operator tests' bar, tests/ops/op_testing.py).
TOLERANCE = {torch.float32: 1e-5, torch.float64: 1e-10}
#: Gradients, relative to their largest magnitude: SSIM's biased variances ``E[x^2] - mu^2`` cancel
#: on flat windows, which in float32 leaves errors of about 1e-7 against ``C2 = 9e-4``.
GRADIENT_TOLERANCE = {torch.float32: 1e-4, torch.float64: 1e-9}

#: Memory layouts of a tensor with given values (see :func:`in_layout`).
LAYOUTS = ("contiguous", "channels_last", "permuted", "sliced", "expanded")

#: Value distributions inside the documented domain of images and errors, [0, 1] (plus a margin
#: augmented images reach): uniform, constant, two-level, tiny, slightly out of range.
DOMAIN_KINDS = ("unit", "constant", "binary", "tiny", "margin")

#: Seeds of the generator that fills a tensor.
SEEDS = st.integers(0, 2**32 - 1)


# -- shapes ---------------------------------------------------------------------------------------


@st.composite
def image_shapes(draw, min_side: int = 2, max_side: int = 9, max_channels: int = 4, max_batch: int = 2):
    """``(B, C, H, W)`` with odd and even sides from ``min_side`` (2x2 images included)."""
    return (
        draw(st.integers(1, max_batch)),
        draw(st.integers(1, max_channels)),
        draw(st.integers(min_side, max_side)),
        draw(st.integers(min_side, max_side)),
    )


# -- values ---------------------------------------------------------------------------------------


def domain_values(shape: Sequence[int], dtype: torch.dtype, kind: str, seed: int) -> torch.Tensor:
    """A contiguous tensor of ``kind`` (one of :data:`DOMAIN_KINDS`) values."""
    generator = torch.Generator().manual_seed(seed)
    uniform = torch.rand(shape, dtype=torch.float64, generator=generator)
    if kind == "unit":
        values = uniform
    elif kind == "constant":
        values = torch.full(shape, float(uniform.flatten()[0]), dtype=torch.float64)
    elif kind == "binary":
        values = (uniform > 0.5).to(torch.float64)
    elif kind == "tiny":
        values = uniform * 1e-6
    elif kind == "margin":
        values = uniform * 2.0 - 0.5
    else:
        raise ValueError(kind)
    return values.to(dtype)


def inject_non_finite(tensor: torch.Tensor, seed: int, fraction: float = 0.15) -> torch.Tensor:
    """A copy of ``tensor`` with about ``fraction`` of its entries NaN, +inf or -inf (at least one)."""
    generator = torch.Generator().manual_seed(seed)
    flat = tensor.detach().clone().reshape(-1)
    count = max(1, int(round(fraction * flat.numel())))
    positions = torch.randperm(flat.numel(), generator=generator)[:count]
    choices = torch.tensor([math.nan, math.inf, -math.inf], dtype=tensor.dtype)
    flat[positions] = choices[torch.randint(0, 3, (count,), generator=generator)]
    return flat.reshape(tensor.shape)


# -- layouts --------------------------------------------------------------------------------------


def in_layout(values: torch.Tensor, layout: str, expand_dim: int = 0) -> torch.Tensor:
    """``values`` (contiguous) in another memory layout, with equal values.

    ``"expanded"`` needs ``values`` constant along ``expand_dim`` (see :func:`expandable`); it
    returns a stride-0 view of one slice. ``"sliced"`` places the values at every other index of
    a tensor twice as large in every dimension, the gaps filled with NaN.
    """
    if layout == "contiguous":
        return values.contiguous()
    if layout == "channels_last":
        if values.dim() == 4:
            return values.contiguous(memory_format=torch.channels_last)
        return values.transpose(-1, -2).contiguous().transpose(-1, -2)
    if layout == "permuted":  # every stride reversed
        order = list(reversed(range(values.dim())))
        return values.permute(order).contiguous().permute(order)
    if layout == "sliced":
        big = torch.full([2 * size + 1 for size in values.shape], math.nan, dtype=values.dtype)
        view = big[tuple(slice(1, None, 2) for _ in values.shape)]
        view.copy_(values)
        return view
    if layout == "expanded":
        one = values.narrow(expand_dim, 0, 1)
        # (the expanded layout needs values constant along the dim)
        torch.testing.assert_close(one.expand_as(values), values, rtol=0, atol=0, equal_nan=True)
        return one.expand_as(values)
    raise ValueError(layout)


def expandable(values: torch.Tensor, dim: int = 0) -> torch.Tensor:
    """``values`` made constant along ``dim`` (the first slice repeated), so it can be expanded."""
    return values.narrow(dim, 0, 1).expand_as(values).contiguous()


@st.composite
def tensors(draw, shape, dtype, kinds=DOMAIN_KINDS, layouts=LAYOUTS, expand_dim: int = 0):
    """A tensor of ``shape``: values of one of ``kinds`` in one of ``layouts``."""
    values = domain_values(shape, dtype, draw(st.sampled_from(kinds)), draw(SEEDS))
    layout = draw(st.sampled_from(layouts))
    if layout == "expanded":
        values = expandable(values, expand_dim)
    return in_layout(values, layout, expand_dim)


# -- cameras and poses ----------------------------------------------------------------------------


@st.composite
def intrinsics(draw, height: int, width: int, dtype: torch.dtype):
    """A well-conditioned pinhole ``K`` (focal lengths of either sign, 0.3 to 30 image widths;
    principal point anywhere near the image; small skew)."""
    fx = draw(st.floats(0.3, 30.0)) * width * draw(st.sampled_from([1.0, -1.0]))
    fy = draw(st.floats(0.3, 30.0)) * height * draw(st.sampled_from([1.0, -1.0]))
    cx = draw(st.floats(-1.0, 2.0)) * width
    cy = draw(st.floats(-1.0, 2.0)) * height
    skew = draw(st.floats(-0.1, 0.1)) * abs(fx)
    return torch.tensor([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=dtype)


def rotation_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """``(..., 3)`` axis-angle -> rotation via the matrix exponential (independent of asanet's so3_exp)."""
    zero = torch.zeros_like(axis_angle[..., 0])
    rx, ry, rz = axis_angle.unbind(-1)
    skew = torch.stack([zero, -rz, ry, rz, zero, -rx, -ry, rx, zero], dim=-1)
    return torch.linalg.matrix_exp(skew.reshape(*axis_angle.shape[:-1], 3, 3))


#: Kinds of pose: generic motions (no pixel lands exactly on a pixel centre), the identity, a
#: half turn, large translations, translations that put points behind the source camera, and
#: non-rigid 3x4 matrices (the warp does not require a rotation).
POSE_KINDS = ("small", "identity", "half_turn", "far", "behind", "affine")
GENERIC_POSE_KINDS = ("small", "half_turn", "far", "behind", "affine")


def poses(batch_shape: Sequence[int], dtype: torch.dtype, kind: str, seed: int, homogeneous: bool) -> torch.Tensor:
    """``(*batch_shape, 3, 4)`` (or ``4, 4`` with an arbitrary, ignored bottom row) transforms of ``kind``."""
    generator = torch.Generator().manual_seed(seed)
    batch_shape = tuple(batch_shape)
    axis_angle = torch.randn(*batch_shape, 3, dtype=torch.float64, generator=generator)
    translation = torch.randn(*batch_shape, 3, 1, dtype=torch.float64, generator=generator)
    if kind == "small":
        rotation, translation = rotation_matrix(0.05 * axis_angle), 0.3 * translation
    elif kind == "identity":
        rotation, translation = torch.eye(3, dtype=torch.float64).expand(*batch_shape, 3, 3), 0 * translation
    elif kind == "half_turn":
        unit = axis_angle / axis_angle.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        rotation, translation = rotation_matrix(math.pi * unit), translation
    elif kind == "far":
        rotation, translation = rotation_matrix(0.2 * axis_angle), 1e4 * translation
    elif kind == "behind":
        translation = translation * 0.1
        translation[..., 2, 0] = -50.0
        rotation = rotation_matrix(0.05 * axis_angle)
    elif kind == "affine":
        rotation = torch.eye(3, dtype=torch.float64) + 0.3 * torch.randn(
            *batch_shape, 3, 3, dtype=torch.float64, generator=generator
        )
    else:
        raise ValueError(kind)
    pose = torch.cat([rotation, translation], dim=-1)
    if homogeneous:
        bottom = torch.randn(*batch_shape, 1, 4, dtype=torch.float64, generator=generator)
        pose = torch.cat([pose, bottom], dim=-2)
    return pose.to(dtype)


# -- the error contract ---------------------------------------------------------------------------


@dataclass
class Refusal:
    """What a refused call raised."""

    error: BaseException


def call_or_refusal(function, *args, names: Sequence[str], **kwargs):
    """Calls ``function``; a ``ValueError``/``TypeError`` must name one of ``names`` and is returned
    as a :class:`Refusal`. Any other exception fails the test (it is a crash, not a refusal)."""
    try:
        return function(*args, **kwargs)
    except (ValueError, TypeError) as error:
        assert_names_argument(error, names)
        return Refusal(error)


def assert_names_argument(error: BaseException, names: Sequence[str]) -> None:
    """The message of ``error`` names one of ``names`` as a word."""
    message = str(error)
    assert any(re.search(rf"\b{re.escape(name)}\b", message) for name in names), (
        f"{type(error).__name__} does not name any of {list(names)}: {message}"
    )


def assert_refused(function, *args, names: Sequence[str], **kwargs) -> BaseException:
    """``function(*args)`` raises ValueError/TypeError naming one of ``names``."""
    with pytest.raises((ValueError, TypeError)) as caught:
        function(*args, **kwargs)
    assert_names_argument(caught.value, names)
    return caught.value


def assert_as_accurate_as_reference(actual: torch.Tensor, expected: torch.Tensor, exact: torch.Tensor, dtype,
                                    atol: float, rtol: float) -> None:
    """Each entry is within ``atol + rtol |expected|`` of the reference's, or at most twice as far
    from the float64 evaluation ``exact`` as the reference's entry is (plus ``atol``); NaN must
    match NaN."""
    difference = (actual - expected).abs().double()
    close = difference <= atol + rtol * expected.abs().double()
    as_accurate = (actual.double() - exact).abs() <= 2 * (expected.double() - exact).abs() + atol
    both_nan = torch.isnan(actual) & torch.isnan(expected)
    bad = ~(close | as_accurate | both_nan)
    assert not bool(bad.any()), (
        f"{int(bad.sum())} of {bad.numel()} entries off: largest difference {float(difference[bad].max())}, "
        f"reference's own error there {float((expected.double() - exact).abs()[bad].max())}"
    )


def ssim_rounding(inputs: Sequence[torch.Tensor], dtype) -> float:
    """The round-off of SSIM as specified (biased variances ``E[x^2] - mu^2``, no epsilon): a
    relative ``eps`` of ``E[x^2]`` in a variance moves SSIM by about ``eps max|x|^2 / C2`` on flat
    windows (``C2 = 0.03^2``), in the reference as in the kernel."""
    magnitude = max(float(t[torch.isfinite(t)].abs().max()) if torch.isfinite(t).any() else 0.0 for t in inputs)
    return 16 * torch.finfo(dtype).eps * max(magnitude, 1.0) ** 2 / 0.03**2


def compare_with_reference(function, reference_function, inputs: Sequence[torch.Tensor], dtype, *extra,
                           rounding=None) -> None:
    """``function(*inputs, *extra)`` and the gradients of a random weighting of it against the
    reference (on contiguous copies) with :func:`assert_as_accurate_as_reference`, the float64
    evaluation of the reference serving as the exact value. ``rounding(inputs, dtype)`` adds the
    formula's own round-off to the output's absolute tolerance."""
    native_inputs = leaves(*inputs)
    reference_inputs = leaves(*(t.contiguous() for t in inputs))
    exact_inputs = leaves(*(t.double() for t in inputs))
    native = function(*native_inputs, *extra)
    expected = reference_function(*reference_inputs, *extra)
    exact = reference_function(*exact_inputs, *extra)
    assert native.shape == expected.shape and native.dtype == dtype
    slack = 0.0 if rounding is None else rounding(inputs, dtype)
    assert_as_accurate_as_reference(native, expected, exact, dtype, TOLERANCE[dtype] + slack, TOLERANCE[dtype])
    if not bool(torch.isfinite(exact).all()):
        return
    got = grads([native], native_inputs)
    want = grads([expected], reference_inputs)
    exact_grads = grads([exact], exact_inputs)
    tolerance = GRADIENT_TOLERANCE[dtype]
    # One scale for all inputs' gradients: where one of them is huge (|z - D'| / (z + D') at z + D'
    # near 0), round-off of that size reaches the others too.
    scale = max([1.0] + [float(e.abs().max()) for e in exact_grads])
    for g, w, e in zip(got, want, exact_grads):
        assert_as_accurate_as_reference(g, w, e, dtype, tolerance * scale + slack * scale, tolerance)


def leaves(*tensors: Optional[torch.Tensor]) -> list:
    """Fresh leaves requiring grad (None stays None), the layout of each kept."""
    return [None if t is None else t.detach().clone(memory_format=torch.preserve_format).requires_grad_()
            for t in tensors]


def grads(output_terms: Sequence[torch.Tensor], inputs: Sequence[torch.Tensor], seed: int = 7) -> list:
    """Gradients of a fixed random weighting of ``output_terms`` with respect to ``inputs`` (zeros when unused)."""
    generator = torch.Generator().manual_seed(seed)
    # Drawn in float32 whatever the dtype: the float64 evaluation of float32 inputs (the exact
    # gradients of compare_with_reference) weighs the outputs alike (randn draws other numbers in float64).
    loss = sum((term * torch.randn(term.shape, generator=generator).to(term.dtype)).sum() for term in output_terms)
    found = torch.autograd.grad(loss, inputs, allow_unused=True)
    return [torch.zeros_like(x) if g is None else g for x, g in zip(inputs, found)]
