"""Properties of the loss terms (asanet.losses) over random shapes, layouts, dtypes and values.

Claimed: the smoothness terms equal a direct transcription of paper eq. 7-8 in every layout,
are non-negative, finite for finite inputs in their domain, scale-invariant (eq. 7) and zero for
affine flows (eq. 8); ``pixel_flow`` is ``coords - (u, v)``; the :class:`~asanet.losses.Objective`
on the fused operators equals the one on the pure-PyTorch references for 1-3 sources, every
phase and odd sizes, loss and gradients. Bad arguments raise ValueError/TypeError naming them.
"""

from __future__ import annotations

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from asanet import ops
from asanet.geometry import pose_vector_to_matrix
from asanet.losses import Objective, ObjectiveConfig, disparity_smoothness, motion_field_smoothness, pixel_flow
from property_strategies import (
    DTYPES,
    LAYOUTS,
    SEEDS,
    TOLERANCE,
    assert_refused,
    domain_values,
    expandable,
    grads,
    in_layout,
    leaves,
    tensors,
)


def examples(fraction: float) -> int:
    """A share of the loaded profile's example count (for the expensive properties)."""
    return max(5, int(settings.default.max_examples * fraction))


@st.composite
def maps(draw, batch, channels, height, width, dtype, kinds=("unit", "constant", "binary", "tiny", "margin")):
    return draw(tensors((batch, channels, height, width), dtype, kinds=kinds))


def smoothness_eq7(disparity: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Paper eq. 7 as Monodepth2's get_smooth_loss, on the mean-normalised disparity."""
    d = disparity / (disparity.mean(dim=(2, 3), keepdim=True) + 1e-7)
    loss = disparity.new_zeros(())
    if d.shape[3] > 1:
        edges = (image[..., :-1] - image[..., 1:]).abs().mean(1, keepdim=True)
        loss = loss + ((d[..., :-1] - d[..., 1:]).abs() * torch.exp(-edges)).mean()
    if d.shape[2] > 1:
        edges = (image[..., :-1, :] - image[..., 1:, :]).abs().mean(1, keepdim=True)
        loss = loss + ((d[..., :-1, :] - d[..., 1:, :]).abs() * torch.exp(-edges)).mean()
    return loss


def smoothness_eq8(flow: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """Paper eq. 8 with central second differences."""
    def second_x(t):
        return t[..., 2:] - 2 * t[..., 1:-1] + t[..., :-2]

    def second_y(t):
        return t[..., 2:, :] - 2 * t[..., 1:-1, :] + t[..., :-2, :]

    return ((second_x(flow).abs() * torch.exp(-second_x(depth).abs())).mean()
            + (second_y(flow).abs() * torch.exp(-second_y(depth).abs())).mean())


@st.composite
def smoothness_case(draw, min_side=1):
    dtype = draw(DTYPES)
    batch, height, width = draw(st.integers(1, 2)), draw(st.integers(min_side, 9)), draw(st.integers(min_side, 9))
    return dtype, batch, height, width


@given(smoothness_case(), st.data())
def test_disparity_smoothness_is_eq7_in_any_layout_non_negative_and_scale_invariant(case, data):
    dtype, batch, height, width = case
    disparity = data.draw(maps(batch, 1, height, width, dtype, kinds=("unit", "constant", "binary")))
    disparity = disparity.contiguous() * 0.98 + 0.01  # DepthNet's sigmoid range
    layout = data.draw(st.sampled_from(LAYOUTS))
    disparity = in_layout(expandable(disparity) if layout == "expanded" else disparity, layout)
    image = data.draw(maps(batch, 3, height, width, dtype))
    native_inputs = leaves(disparity, image)
    reference_inputs = leaves(disparity.contiguous(), image.contiguous())
    loss = disparity_smoothness(*native_inputs)
    expected = smoothness_eq7(*reference_inputs)
    assert loss.dim() == 0 and loss.dtype == dtype and bool(torch.isfinite(loss)) and float(loss.detach()) >= 0
    tolerance = 10 * TOLERANCE[dtype]
    torch.testing.assert_close(loss, expected, rtol=tolerance, atol=tolerance)
    if height == width == 1:  # no differences at all: a constant 0 (no gradient graph)
        assert float(loss.detach()) == 0
    else:
        for got, want in zip(grads([loss], native_inputs), grads([expected], reference_inputs)):
            torch.testing.assert_close(got, want, rtol=tolerance, atol=tolerance * max(1.0, float(want.abs().max())))
    # Scale-invariant up to the 1e-7 that stabilises the normalisation d / (mean(d) + 1e-7).
    factor = data.draw(st.sampled_from([1e-3, 0.5, 3.0, 64.0]))
    stabiliser = 2e-7 / (min(1.0, factor) * float(disparity.amin()))
    torch.testing.assert_close(disparity_smoothness(disparity * factor, image), loss,
                               rtol=stabiliser + 1e3 * TOLERANCE[dtype], atol=1e3 * TOLERANCE[dtype])


@given(smoothness_case(min_side=3), st.data())
def test_motion_field_smoothness_is_eq8_and_zero_for_affine_flows(case, data):
    dtype, batch, height, width = case
    flow = in_layout(domain_values((batch, 2, height, width), dtype, "margin", data.draw(SEEDS)) * 20,
                     data.draw(st.sampled_from(["contiguous", "channels_last", "permuted", "sliced"])))
    depth = in_layout(domain_values((batch, 1, height, width), dtype, "unit", data.draw(SEEDS)) * 80 + 0.1,
                      data.draw(st.sampled_from(["contiguous", "permuted", "sliced"])))
    loss = motion_field_smoothness(flow, depth)
    tolerance = 10 * TOLERANCE[dtype]
    assert bool(torch.isfinite(loss)) and float(loss) >= 0
    torch.testing.assert_close(loss, smoothness_eq8(flow.contiguous(), depth.contiguous()), rtol=tolerance,
                               atol=tolerance * max(1.0, float(flow.abs().max())))
    a, b, c, d, e, f = data.draw(st.lists(st.floats(-3, 3), min_size=6, max_size=6))
    v, u = torch.meshgrid(torch.arange(height, dtype=dtype), torch.arange(width, dtype=dtype), indexing="ij")
    affine = torch.stack([a * u + b * v + c, d * u + e * v + f]).expand(batch, 2, height, width)
    torch.testing.assert_close(motion_field_smoothness(affine, depth), torch.zeros((), dtype=dtype),
                               rtol=0, atol=1e3 * TOLERANCE[dtype] * 10)


@given(smoothness_case(), st.data())
def test_pixel_flow_is_coords_minus_the_pixel_grid(case, data):
    dtype, batch, height, width = case
    coords = data.draw(maps(batch, 2, height, width, dtype))
    flow = pixel_flow(coords)
    v, u = torch.meshgrid(torch.arange(height, dtype=dtype), torch.arange(width, dtype=dtype), indexing="ij")
    torch.testing.assert_close(flow, coords - torch.stack([u, v]), rtol=0, atol=0)


@given(smoothness_case(min_side=3), st.sampled_from(["disparity", "image", "flow", "depth", "coords"]), st.data())
def test_smoothness_terms_refuse_bad_arguments_naming_them(case, name, data):
    dtype, batch, height, width = case
    good = {
        "disparity": torch.rand(batch, 1, height, width, dtype=dtype),
        "image": torch.rand(batch, 3, height, width, dtype=dtype),
        "flow": torch.rand(batch, 2, height, width, dtype=dtype),
        "depth": torch.rand(batch, 1, height, width, dtype=dtype) + 1,
        "coords": torch.rand(batch, 2, height, width, dtype=dtype),
    }
    value = good[name]
    candidates = [
        value[0], value.tolist(), value.to(torch.int32), value[:, :, :, None],
        torch.rand(batch, value.shape[1] + 2, height, width, dtype=dtype),
        None, "image.png",
    ]
    if name != "coords":  # another batch or size than the other argument's (coords has no other)
        candidates += [torch.rand(batch + 1, value.shape[1], height, width, dtype=dtype),
                       torch.rand(batch, value.shape[1], height + 1, width, dtype=dtype)]
    bad = data.draw(st.sampled_from(candidates))
    arguments = dict(good, **{name: bad})
    if name == "image" and isinstance(bad, torch.Tensor) and bad.dim() == 4 and bad.shape[0] == batch \
            and bad.shape[-2:] == (height, width):
        return  # any channel count is an image
    if name in ("disparity", "image"):
        assert_refused(disparity_smoothness, arguments["disparity"], arguments["image"], names=[name])
    elif name in ("flow", "depth"):
        assert_refused(motion_field_smoothness, arguments["flow"], arguments["depth"], names=[name])
    else:
        assert_refused(pixel_flow, arguments["coords"], names=[name])


# -- the objective --------------------------------------------------------------------------------


@st.composite
def objective_inputs(draw):
    dtype = draw(DTYPES)
    sources = draw(st.integers(1, 3))
    phase = draw(st.sampled_from([1, 2, 3]))
    scales = draw(st.integers(1, 2))
    batch, height, width = draw(st.integers(1, 2)), draw(st.integers(3, 9)), draw(st.integers(3, 9))
    generator = torch.Generator().manual_seed(draw(SEEDS))

    def rand(*shape):
        return torch.rand(*shape, dtype=dtype, generator=generator)

    def disparities():
        return [rand(batch, 1, -(-height // 2**s), -(-width // 2**s)) * 0.98 + 0.01 for s in range(scales)]

    layout = draw(st.sampled_from(LAYOUTS))
    target = in_layout(expandable(rand(batch, 3, height, width)) if layout == "expanded" else
                       rand(batch, 3, height, width), layout)
    images = [rand(batch, 3, height, width) for _ in range(sources)]
    K = torch.tensor([[0.6 * width, 0, width / 2 - 0.3], [0, 1.9 * height, height / 2 - 0.2], [0, 0, 1]], dtype=dtype)
    pose_vectors = [torch.cat([0.02 * torch.randn(batch, 3, dtype=dtype, generator=generator),
                               0.2 * torch.randn(batch, 3, dtype=dtype, generator=generator)], 1)
                    for _ in range(sources)]
    residuals = [[0.01 * torch.randn(batch, 6, -(-height // 2**s), -(-width // 2**s), dtype=dtype,
                                     generator=generator) for s in range(scales)] for _ in range(sources)]
    config = ObjectiveConfig(num_scales=scales, auto_mask=draw(st.booleans()),
                             auto_mask_ego_motion=draw(st.booleans()),
                             padding_mode=draw(st.sampled_from(["border", "zeros"])),
                             geometric_weight=draw(st.sampled_from([0.0, 0.1])))
    return dict(dtype=dtype, phase=phase, config=config, target=target, sources=images, K=K,
                target_disparities=disparities(),
                source_disparities=[disparities() for _ in range(sources)],
                pose_vectors=pose_vectors, motion_residuals=residuals if phase in (2, 3) else None)


def evaluate(operators, inputs):
    """The objective's loss and its gradients with respect to the disparities, poses and residuals."""
    target_disparities = leaves(*inputs["target_disparities"])
    pose_vectors = leaves(*inputs["pose_vectors"])
    residuals = None
    if inputs["motion_residuals"] is not None:
        residuals = [leaves(*per_source) for per_source in inputs["motion_residuals"]]
    objective = Objective(inputs["config"], operators=operators)
    result = objective(
        inputs["phase"], inputs["target"], inputs["sources"], inputs["K"], target_disparities,
        inputs["source_disparities"], [pose_vector_to_matrix(p) for p in pose_vectors], residuals,
    )
    differentiable = target_disparities + pose_vectors + ([r for per in residuals for r in per] if residuals else [])
    return result, grads([result.loss], differentiable)


@settings(max_examples=examples(0.5))
@given(objective_inputs())
def test_objective_on_the_fused_operators_equals_the_objective_on_the_references(inputs):
    dtype = inputs["dtype"]
    native, native_grads = evaluate(ops, inputs)
    expected, expected_grads = evaluate(ops.reference, inputs)
    assert bool(torch.isfinite(native.loss)) and float(native.loss.detach()) >= 0
    tolerance = 100 * TOLERANCE[dtype]
    torch.testing.assert_close(native.loss, expected.loss, rtol=tolerance, atol=tolerance)
    assert native.terms.keys() == expected.terms.keys()
    for name in native.terms:
        torch.testing.assert_close(native.terms[name], expected.terms[name], rtol=tolerance, atol=tolerance, msg=name)
    for got, want in zip(native_grads, expected_grads):
        torch.testing.assert_close(got, want, rtol=1e2 * tolerance, atol=1e2 * tolerance * max(1.0, float(
            want.abs().max())))
