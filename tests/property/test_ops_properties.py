"""Properties of the fused operators (asanet.ops) over random shapes, layouts, dtypes and values.

What is claimed, per operator:

- Inside the documented domain (images and errors in [0, 1] with a margin, positive or mixed
  depths, well-conditioned cameras, any pose) every output and gradient matches the pure-PyTorch
  reference (asanet.ops.reference) to the operator tests' tolerance, in every memory layout
  (contiguous, channels-last, permuted, sliced with NaN in the gaps, expanded).
- With NaN or infinity in an input, nothing crashes; an output is non-finite exactly where it
  depends on a non-finite input (ssim, photometric_error: the reflected 3x3 window;
  geometric_error, auto_select: the same pixel, as the reference), and matches the reference
  everywhere else.
- Arguments outside the contract raise ValueError or TypeError naming the argument.

inverse_warp has one documented difference from the reference: where the projected coordinates
are not finite, ``warped`` is NaN (``grid_sample``'s border padding reads some pixel there).
"""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from hypothesis import assume, given
from hypothesis import strategies as st

from asanet import ops
from asanet.ops import reference
from property_strategies import (
    DOMAIN_KINDS,
    DTYPES,
    GENERIC_POSE_KINDS,
    LAYOUTS,
    POSE_KINDS,
    SEEDS,
    TOLERANCE,
    assert_refused,
    compare_with_reference,
    domain_values,
    expandable,
    grads,
    image_shapes,
    in_layout,
    inject_non_finite,
    intrinsics,
    leaves,
    poses,
    ssim_rounding,
    tensors,
)

#: The kernels against their references on drawn inputs, in the build for the CPU (scripts/test.sh
#: reruns these as smaller CPUs).
pytestmark = pytest.mark.isa

#: Which inputs auto_select is given, in the order (pe_rigid, pe_identity, pe_dynamic, ge_rigid,
#: ge_dynamic): every combination its rule allows, and those it refuses.
ALLOWED_SELECTIONS = [
    (1, 0, 0, 0, 0), (1, 1, 0, 0, 0), (1, 1, 0, 1, 0), (1, 1, 1, 0, 0), (1, 1, 1, 1, 1), (1, 0, 1, 1, 1),
    (1, 0, 1, 0, 0), (1, 0, 0, 1, 0),
]
REFUSED_SELECTIONS = [(1, 1, 1, 1, 0), (1, 0, 0, 0, 1), (1, 1, 0, 1, 1), (1, 1, 1, 0, 1)]


def window_reach(bad: torch.Tensor, across_channels: bool) -> torch.Tensor:
    """Pixels whose reflected 3x3 window (in the same channel, or in any channel) holds a ``bad`` entry."""
    marked = bad.to(torch.float64)
    if across_channels:
        marked = marked.amax(1, keepdim=True)
    return F.max_pool2d(F.pad(marked, (1, 1, 1, 1), mode="reflect"), 3, 1) > 0


# -- ssim and photometric_error -------------------------------------------------------------------


@st.composite
def image_pairs(draw):
    dtype = draw(DTYPES)
    shape = draw(image_shapes())
    return dtype, draw(tensors(shape, dtype)), draw(tensors(shape, dtype))


@given(image_pairs())
def test_ssim_and_its_gradients_match_the_reference(pair):
    dtype, x, y = pair
    compare_with_reference(ops.ssim, reference.ssim, (x, y), dtype, rounding=ssim_rounding)


@given(image_pairs(), st.one_of(st.floats(0, 1), st.sampled_from([0.0, 1.0, 0, 1])))
def test_photometric_error_and_its_gradients_match_the_reference(pair, alpha):
    dtype, pred, target = pair
    compare_with_reference(
        ops.photometric_error, reference.photometric_error, (pred, target), dtype, alpha, rounding=ssim_rounding
    )


@given(image_pairs(), SEEDS, st.sampled_from(["first", "second", "both"]))
def test_ssim_and_photometric_error_are_non_finite_exactly_where_a_window_holds_a_non_finite_input(pair, seed, which):
    dtype, x, y = pair
    x = inject_non_finite(x, seed) if which in ("first", "both") else x
    y = inject_non_finite(y, seed + 1) if which in ("second", "both") else y
    bad = ~torch.isfinite(x) | ~torch.isfinite(y)
    for function, across_channels in ((ops.ssim, False), (ops.photometric_error, True)):
        native = function(x, y)
        expected = getattr(reference, function.__name__)(x, y)
        reach = window_reach(bad, across_channels).expand_as(native)
        assert torch.equal(~torch.isfinite(native), reach), function.__name__
        slack = ssim_rounding([x, y], dtype)  # (the finite values; flat windows round off as in the reference)
        torch.testing.assert_close(native[~reach], expected[~reach], atol=TOLERANCE[dtype] + slack,
                                   rtol=TOLERANCE[dtype])


@given(image_pairs(), st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).filter(lambda a: not 0 <= a <= 1),
    st.sampled_from([True, False, None, "0.5", [0.5], torch.tensor(0.5)]),
))
def test_photometric_error_refuses_an_alpha_outside_0_1_naming_it(pair, alpha):
    _, pred, target = pair
    assert_refused(ops.photometric_error, pred, target, alpha, names=["alpha"])


@given(st.data())
def test_image_operators_refuse_bad_images_naming_the_argument(data):
    dtype = data.draw(DTYPES)
    shape = data.draw(image_shapes(min_side=2))
    good = torch.rand(shape, dtype=dtype)
    bad, names = data.draw(st.sampled_from([
        (good[..., :1, :], ["x", "pred", "y", "target"]),  # 1 row: smaller than 2x2, or another shape
        (good[:, :, :, :1], ["x", "pred", "y", "target"]),
        (good[0], ["x", "pred", "y", "target"]),  # 3 dimensions
        (good.to(torch.float16), ["x", "pred", "y", "target"]),
        (good.to(torch.int64), ["x", "pred", "y", "target"]),
        (good.to(torch.float64 if dtype == torch.float32 else torch.float32), ["x", "pred", "y", "target"]),
        (good.tolist(), ["x", "pred", "y", "target"]),
        (good[:0], ["x", "pred", "y", "target"]),
        (torch.rand(shape[0], shape[1] + 1, shape[2], shape[3], dtype=dtype), ["y", "target"]),
    ]))
    first = data.draw(st.booleans())
    for function in (ops.ssim, ops.photometric_error):
        arguments = (bad, good) if first else (good, bad)
        assert_refused(function, *arguments, names=names)


# -- geometric_error ------------------------------------------------------------------------------

SPECIAL_DEPTHS = [0.0, -0.0, -1.0, 1e-30, 1e30, 3e38, math.nan, math.inf, -math.inf]


@st.composite
def depth_maps(draw, shape, dtype):
    """Depths in [0.5, 20] m, some entries replaced by zeros, negatives, extremes or non-finite values."""
    generator = torch.Generator().manual_seed(draw(SEEDS))
    values = 0.5 + 19.5 * torch.rand(shape, dtype=torch.float64, generator=generator)
    specials = draw(st.lists(st.sampled_from(SPECIAL_DEPTHS), max_size=4))
    flat = values.reshape(-1)
    for special in specials:
        flat[draw(st.integers(0, flat.numel() - 1))] = special
    return in_layout(values.to(dtype), draw(st.sampled_from(["contiguous", "permuted", "sliced"])))


@given(st.data())
def test_geometric_error_matches_the_reference_everywhere_including_degenerate_depths(data):
    dtype = data.draw(DTYPES)
    batch, _, height, width = data.draw(image_shapes(min_side=1))
    shape = (batch, 1, height, width)
    z, sampled = data.draw(depth_maps(shape, dtype)), data.draw(depth_maps(shape, dtype))
    compare_with_reference(ops.geometric_error, reference.geometric_error, (z, sampled), dtype)
    native = ops.geometric_error(z, sampled)
    finite = torch.isfinite(z) & torch.isfinite(sampled) & (z > 0) & (sampled > 0)
    assert bool(((native[finite] >= 0) & (native[finite] <= 1)).all())  # in [0, 1] for positive depths


# -- auto_select ----------------------------------------------------------------------------------


@st.composite
def error_maps(draw, shape, dtype, non_finite: bool):
    """Errors with many ties (a few levels) or uniform, in any layout; NaN/inf entries if ``non_finite``."""
    generator = torch.Generator().manual_seed(draw(SEEDS))
    if draw(st.booleans()):
        levels = torch.tensor([0.0, 0.25, 0.5, 1.0, 2.0], dtype=torch.float64)
        values = levels[torch.randint(0, 5, shape, generator=generator)]
    else:
        values = torch.rand(shape, dtype=torch.float64, generator=generator)
    values = values.to(dtype)
    if non_finite and draw(st.booleans()):
        values = inject_non_finite(values, draw(SEEDS), fraction=0.1)
    layout = draw(st.sampled_from(LAYOUTS))
    if layout == "expanded":
        values = expandable(values, 0)
    return in_layout(values, layout)


@st.composite
def selections(draw, non_finite: bool = False, allowed=ALLOWED_SELECTIONS):
    dtype = draw(DTYPES)
    shape = (draw(st.integers(1, 2)), draw(st.integers(1, 3)), draw(st.integers(1, 6)), draw(st.integers(1, 6)))
    present = draw(st.sampled_from(allowed))
    inputs = [draw(error_maps(shape, dtype, non_finite)) if flag else None for flag in present]
    eta = draw(st.one_of(st.floats(0.01, 10.0), st.sampled_from([1.2, 1, 1e-9, 1e9])))
    return dtype, inputs, eta


def assert_same_selection(native, expected) -> None:
    for name, got, want in zip(expected._fields, native, expected):
        assert (got is None) == (want is None), name
        if want is not None:
            torch.testing.assert_close(got, want, rtol=0, atol=0, equal_nan=True, msg=name)


@given(selections())
def test_auto_select_and_its_gradients_equal_the_reference_with_ties_and_any_layout(selection):
    dtype, inputs, eta = selection
    native_inputs, reference_inputs = leaves(*inputs), leaves(*(None if t is None else t.contiguous() for t in inputs))
    native = ops.auto_select(*native_inputs, eta=eta)
    expected = reference.auto_select(*reference_inputs, eta=eta)
    assert_same_selection(native, expected)
    differentiable = [index for index in (0, 2, 3, 4) if inputs[index] is not None]
    outputs = lambda result: [output for output in (result.pe, result.ge) if output is not None]  # noqa: E731
    got = grads(outputs(native), [native_inputs[index] for index in differentiable])
    want = grads(outputs(expected), [reference_inputs[index] for index in differentiable])
    for index, g, w in zip(differentiable, got, want):
        torch.testing.assert_close(g, w, rtol=0, atol=0, msg=f"gradient of input {index}")


@given(selections(non_finite=True))
def test_auto_select_with_non_finite_errors_equals_the_reference(selection):
    dtype, inputs, eta = selection
    assert_same_selection(ops.auto_select(*inputs, eta=eta), reference.auto_select(*inputs, eta=eta))


@given(selections(allowed=REFUSED_SELECTIONS))
def test_auto_select_refuses_the_combinations_its_rule_does_not_define(selection):
    _, inputs, eta = selection
    assert_refused(ops.auto_select, *inputs, eta=eta, names=["ge_dynamic"])


@given(selections(), st.one_of(st.floats(max_value=0), st.sampled_from([math.nan, math.inf, True, None, "1.2"])))
def test_auto_select_refuses_an_eta_that_is_not_positive_and_finite(selection, eta):
    _, inputs, _ = selection
    assert_refused(ops.auto_select, *inputs, eta=eta, names=["eta"])


# -- inverse_warp ---------------------------------------------------------------------------------

DEPTH_KINDS = ("positive", "constant", "tiny", "mixed_sign", "huge")


def depth_values(shape, dtype, kind: str, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    uniform = torch.rand(shape, dtype=torch.float64, generator=generator)
    values = {
        "positive": 0.1 + 99.9 * uniform,
        "constant": torch.full(shape, 1.0 + 10 * float(uniform.flatten()[0]), dtype=torch.float64),
        "tiny": 1e-4 + 1e-3 * uniform,
        "mixed_sign": 20 * uniform - 5,
        "huge": 1e3 * 10 ** (3 * uniform),
    }[kind]
    return values.to(dtype)


@st.composite
def warp_cases(draw, pose_kinds=POSE_KINDS):
    """``(dtype, src, depth, K, pose, padding_mode)``: any layout of each, global or per-pixel poses."""
    dtype = draw(DTYPES)
    batch, channels, height, width = draw(image_shapes(max_side=8, max_channels=5))
    src = draw(tensors((batch, channels, height, width), dtype))
    depth_layout = draw(st.sampled_from(["contiguous", "permuted", "sliced", "expanded"]))
    depth = depth_values((batch, 1, height, width), dtype, draw(st.sampled_from(DEPTH_KINDS)), draw(SEEDS))
    depth = in_layout(expandable(depth) if depth_layout == "expanded" else depth, depth_layout)
    K = draw(intrinsics(height, width, dtype))
    if draw(st.booleans()):
        K = in_layout(K.expand(batch, 3, 3).contiguous(), draw(st.sampled_from(["contiguous", "permuted", "sliced"])))
    per_pixel = draw(st.booleans())
    pose_shape = (batch, height, width) if per_pixel else (batch,)
    pose = poses(pose_shape, dtype, draw(st.sampled_from(pose_kinds)), draw(SEEDS), draw(st.booleans()))
    pose = in_layout(pose, draw(st.sampled_from(["contiguous", "permuted", "sliced"])))
    return dtype, src, depth, K, pose, draw(st.sampled_from(["border", "zeros"]))


def near_a_decision(coords: torch.Tensor, z: torch.Tensor, height: int, width: int, dtype) -> torch.Tensor:
    """Pixels where round-off may flip ``valid``: ``(u', v')`` on the image edge or ``z`` at its clamp."""
    slack = 1e3 * TOLERANCE[dtype]
    u, v = coords[:, 0:1], coords[:, 1:2]
    edge = lambda value, limit: ((value.abs() <= slack * (1 + value.abs()))  # noqa: E731
                                 | ((value - limit).abs() <= slack * (1 + value.abs())))
    return edge(u, width - 1) | edge(v, height - 1) | ((z - 1e-3).abs() <= slack * 1e-3)


def coordinate_magnitude(depth, K, pose, z) -> torch.Tensor:
    """``(B, 1, H, W)``: the size of the terms that sum to ``(u', v')``, ``|K| (|R| |K^-1| |p| |D| + |t|) / z``
    (their round-off is what the coordinates carry: large behind the camera, where z is clamped)."""
    batch, _, height, width = depth.shape
    K = K.double().expand(batch, 3, 3)
    pixels = reference.pixel_grid(height, width, torch.float64, depth.device).abs()
    backprojected = (torch.linalg.inv(K).abs() @ pixels) * depth.double().abs().reshape(batch, 1, -1)  # (B, 3, N)
    pose = pose.double()[..., :3, :].abs()
    if pose.dim() == 3:
        moved = pose[:, :, :3] @ backprojected + pose[:, :, 3:]
    else:
        per_pixel = pose.reshape(batch, height * width, 3, 4)
        moved = torch.einsum("bnij,bjn->bin", per_pixel[..., :3], backprojected) + per_pixel[..., 3].transpose(1, 2)
    projected = (K.abs() @ moved)[:, :2].amax(1, keepdim=True)
    return projected.reshape(batch, 1, height, width) / z.double()


def assert_warp_matches(native, expected, src, dtype, magnitude, where=None) -> None:
    """z to a relative tolerance, coords relative to the ``magnitude`` of their terms, valid exactly
    away from decisions, warped within what the difference of the coordinates can explain
    (bilinear sampling moves at most 2 max|src| per pixel)."""
    height, width = src.shape[-2:]
    where = torch.ones_like(expected.z, dtype=torch.bool) if where is None else where
    relative = 100 * TOLERANCE[dtype]
    z_scale = float(expected.z[where].abs().max()) if where.any() else 1.0
    torch.testing.assert_close(native.z[where], expected.z[where], rtol=relative, atol=relative * z_scale)
    coordinate_error = (native.coords - expected.coords).double().abs().amax(1, keepdim=True)
    allowed = relative * (1 + magnitude)
    off = where & ~(coordinate_error <= allowed)
    assert not bool(off.any()), f"coords off by {float(coordinate_error[off].max())} where {int(off.sum())} pixels"
    ambiguous = near_a_decision(expected.coords, expected.z, height, width, dtype)
    settled = where & ~ambiguous
    assert torch.equal(native.valid[settled], expected.valid[settled])
    assert bool(((native.valid == 0) | (native.valid == 1)).all())
    brightest = max(1.0, float(src[torch.isfinite(src)].abs().max()) if torch.isfinite(src).any() else 1.0)
    coordinate_error = (native.coords - expected.coords).abs().sum(1, keepdim=True)
    coordinate_error = coordinate_error + TOLERANCE[dtype] * expected.coords.abs().sum(1, keepdim=True)
    bound = brightest * (TOLERANCE[dtype] + 2 * coordinate_error)
    difference = (native.warped - expected.warped).abs()
    finite = where.expand_as(difference) & torch.isfinite(expected.warped)
    excess = (difference - bound.expand_as(difference))[finite]
    assert excess.numel() == 0 or float(excess.max()) <= 0, f"warped off by {float(difference[finite].max())}"


def reference_warp(src, depth, K, pose, padding_mode):
    return reference.inverse_warp(src.contiguous(), depth.contiguous(), K.contiguous(),
                                  pose[..., :3, :].contiguous(), padding_mode)


@given(warp_cases())
def test_inverse_warp_matches_the_reference_for_any_layout_camera_and_pose(case):
    dtype, src, depth, K, pose, padding_mode = case
    native = ops.inverse_warp(src, depth, K, pose, padding_mode)
    expected = reference_warp(src, depth, K, pose, padding_mode)
    batch, channels, height, width = src.shape
    shapes = [(batch, channels, height, width), (batch, 2, height, width), (batch, 1, height, width)] + [
        (batch, 1, height, width)]
    assert [tuple(t.shape) for t in native] == shapes and all(t.dtype == dtype for t in native)
    assert all(bool(torch.isfinite(t).all()) for t in native)  # finite inputs, finite outputs
    assert bool((native.z >= 1e-3).all())
    assert_warp_matches(native, expected, src, dtype, coordinate_magnitude(depth, K, pose, expected.z))


@given(warp_cases(pose_kinds=GENERIC_POSE_KINDS))
def test_inverse_warp_gradients_match_the_reference_for_generic_poses(case):
    """Generic poses: no pixel lands exactly on a pixel centre, where bilinear sampling has a kink
    and the two implementations may pick different one-sided derivatives."""
    dtype, src, depth, K, pose, padding_mode = case
    native_inputs = leaves(src, depth, pose)
    reference_inputs = leaves(src.contiguous(), depth.contiguous(), pose.contiguous())
    native = ops.inverse_warp(native_inputs[0], native_inputs[1], K, native_inputs[2], padding_mode)
    expected = reference.inverse_warp(reference_inputs[0], reference_inputs[1], K.contiguous(),
                                      reference_inputs[2][..., :3, :], padding_mode)
    # coords scaled down: behind the camera they are divided by the clamped z and are huge.
    height, width = src.shape[-2:]
    assume(not bool(near_a_decision(expected.coords, expected.z, height, width, dtype).any()))
    got = grads([native.warped, native.coords * 1e-3, native.z], native_inputs)
    want = grads([expected.warped, expected.coords * 1e-3, expected.z], reference_inputs)
    relative = 1e3 * TOLERANCE[dtype]
    for name, g, w in zip(("src", "depth", "src_T_tgt"), got, want):
        torch.testing.assert_close(g, w, rtol=relative, atol=relative * max(1.0, float(w.abs().max())), msg=name)


@given(warp_cases(), SEEDS, st.sampled_from(["src", "depth", "src_T_tgt"]))
def test_inverse_warp_with_non_finite_inputs_is_non_finite_only_where_they_reach(case, seed, which):
    dtype, src, depth, K, pose, padding_mode = case
    src, depth, pose = src.contiguous(), depth.contiguous(), pose.contiguous()
    if which == "src":
        src = inject_non_finite(src, seed)
    elif which == "depth":
        depth = inject_non_finite(depth, seed)
    else:
        pose = inject_non_finite(pose[..., :3, :], seed, fraction=0.05)
    native = ops.inverse_warp(src, depth, K, pose, padding_mode)
    expected = reference_warp(src, depth, K, pose, padding_mode)
    geometry_finite = torch.isfinite(expected.coords).all(1, keepdim=True) & torch.isfinite(expected.z)
    assert torch.equal(torch.isfinite(native.coords).all(1, keepdim=True) & torch.isfinite(native.z),
                       geometry_finite)
    assert bool((native.valid[~geometry_finite] == 0).all())
    assert bool(torch.isnan(native.warped[(~geometry_finite).expand_as(native.warped)]).all())
    finite_src = src.clone()
    finite_src[~torch.isfinite(finite_src)] = 0
    magnitude = coordinate_magnitude(depth.nan_to_num(0, 0, 0), K, pose.nan_to_num(0, 0, 0), expected.z.nan_to_num(1))
    compared = geometry_finite
    if which == "src":
        # Off pixel centres, non-finite exactly where the reference's bilinear taps read a non-finite
        # value. On a centre (the identity pose) the kernel reads that pixel alone, while grid_sample's
        # normalised coordinates land a rounding error off it and weigh a neighbour in as well.
        # (border padding clamps the coordinates onto the edge pixels' centres first)
        height, width = src.shape[-2:]
        limits = torch.tensor([width - 1, height - 1], dtype=expected.coords.dtype).view(1, 2, 1, 1)
        sampled = torch.minimum(expected.coords.clamp(min=0), limits) if padding_mode == "border" else expected.coords
        fraction = (sampled - sampled.round()).abs().amin(1, keepdim=True)
        compared = geometry_finite & (fraction > 1e-3)
        mask = compared.expand_as(native.warped)
        assert torch.equal(torch.isfinite(native.warped[mask]), torch.isfinite(expected.warped[mask]))
    assert_warp_matches(native, expected, finite_src, dtype, magnitude, where=compared)


@given(warp_cases(), st.sampled_from(["singular", "nan", "inf", "rank"]))
def test_inverse_warp_refuses_a_degenerate_or_non_finite_camera_naming_K(case, degeneracy):
    _, src, depth, K, pose, padding_mode = case
    K = K.clone()
    if degeneracy == "singular":
        K[..., 0, 0] = 0.0
        K[..., 0, 1] = 0.0
    elif degeneracy == "nan":
        K[..., 1, 2] = math.nan
    elif degeneracy == "inf":
        K[..., 0, 0] = math.inf
    else:
        K[..., 2, :] = K[..., 0, :]
    assert_refused(ops.inverse_warp, src, depth, K, pose, padding_mode, names=["K"])


@given(warp_cases(), st.sampled_from([
    ("src", lambda a: a["src"][0]), ("src", lambda a: a["src"][..., :1]), ("src", lambda a: a["src"].half()),
    ("depth", lambda a: a["depth"][:, :, :-1]), ("depth", lambda a: a["depth"].expand(-1, 2, -1, -1)),
    ("depth", lambda a: a["depth"].double() if a["depth"].dtype == torch.float32 else a["depth"].float()),
    ("K", lambda a: torch.eye(4, dtype=a["src"].dtype)), ("K", lambda a: a["K"].tolist()),
    ("src_T_tgt", lambda a: a["src_T_tgt"][..., :2, :]), ("src_T_tgt", lambda a: a["src_T_tgt"][:1].expand(
        a["src"].shape[0] + 1, *a["src_T_tgt"].shape[1:])),
    ("src_T_tgt", lambda a: a["src_T_tgt"].to(torch.int64)),
    ("padding_mode", lambda a: "reflection"), ("padding_mode", lambda a: None),
]))
def test_inverse_warp_refuses_bad_arguments_naming_them(case, change):
    _, src, depth, K, pose, padding_mode = case
    arguments = dict(src=src, depth=depth, K=K, src_T_tgt=pose, padding_mode=padding_mode)
    name, make_bad = change
    arguments[name] = make_bad(arguments)
    assert_refused(ops.inverse_warp, **arguments, names=[name])


def test_strategies_reach_the_documented_kinds():
    """Every kind the strategies name is one the generators implement."""
    for kind in DOMAIN_KINDS:
        assert domain_values((1, 1, 2, 2), torch.float32, kind, 0).shape == (1, 1, 2, 2)
    for kind in DEPTH_KINDS:
        assert depth_values((1, 1, 2, 2), torch.float64, kind, 0).shape == (1, 1, 2, 2)
    for kind in POSE_KINDS:
        assert poses((2,), torch.float64, kind, 0, homogeneous=True).shape == (2, 4, 4)
