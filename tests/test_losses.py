"""The objective's terms against direct evaluations of the paper's equations (asanet.losses)."""

import math

import pytest
import torch
import torch.nn.functional as F

from asanet import ops
from asanet.losses import (
    Objective,
    ObjectiveConfig,
    disparity_smoothness,
    map_mean,
    motion_field_smoothness,
    pixel_flow,
)
from asanet.networks.depth import disp_to_depth


def monodepth2_get_smooth_loss(disp, img):
    """Monodepth2's ``layers.get_smooth_loss`` as published (transcribed)."""
    grad_disp_x = torch.abs(disp[:, :, :, :-1] - disp[:, :, :, 1:])
    grad_disp_y = torch.abs(disp[:, :, :-1, :] - disp[:, :, 1:, :])
    grad_img_x = torch.mean(torch.abs(img[:, :, :, :-1] - img[:, :, :, 1:]), 1, keepdim=True)
    grad_img_y = torch.mean(torch.abs(img[:, :, :-1, :] - img[:, :, 1:, :]), 1, keepdim=True)
    grad_disp_x *= torch.exp(-grad_img_x)
    grad_disp_y *= torch.exp(-grad_img_y)
    return grad_disp_x.mean() + grad_disp_y.mean()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_disparity_smoothness_is_monodepth2_on_the_mean_normalised_disparity(seed):
    generator = torch.Generator().manual_seed(seed)
    disparity = torch.rand(3, 1, 6, 9, dtype=torch.float64, generator=generator) + 0.05
    image = torch.rand(3, 3, 6, 9, dtype=torch.float64, generator=generator)
    normalised = disparity / (disparity.mean(dim=(2, 3), keepdim=True) + 1e-7)
    expected = monodepth2_get_smooth_loss(normalised, image)
    torch.testing.assert_close(disparity_smoothness(disparity, image), expected, rtol=0, atol=1e-12)


def test_disparity_smoothness_matches_a_loop_over_pixels():
    generator = torch.Generator().manual_seed(3)
    disparity = torch.rand(2, 1, 4, 5, dtype=torch.float64, generator=generator) + 0.1
    image = torch.rand(2, 3, 4, 5, dtype=torch.float64, generator=generator)
    total_x = total_y = 0.0
    for b in range(2):
        d = disparity[b, 0] / disparity[b, 0].mean()
        for v in range(4):
            for u in range(5):
                if u + 1 < 5:
                    edge = sum(abs(float(image[b, c, v, u] - image[b, c, v, u + 1])) for c in range(3)) / 3
                    total_x += abs(float(d[v, u] - d[v, u + 1])) * math.exp(-edge)
                if v + 1 < 4:
                    edge = sum(abs(float(image[b, c, v, u] - image[b, c, v + 1, u])) for c in range(3)) / 3
                    total_y += abs(float(d[v, u] - d[v + 1, u])) * math.exp(-edge)
    expected = total_x / (2 * 4 * 4) + total_y / (2 * 3 * 5)
    assert float(disparity_smoothness(disparity, image)) == pytest.approx(expected, rel=1e-6)


def test_disparity_smoothness_is_zero_for_a_constant_disparity_and_scale_invariant():
    image = torch.rand(1, 3, 5, 7, dtype=torch.float64)
    assert float(disparity_smoothness(torch.full((1, 1, 5, 7), 0.3, dtype=torch.float64), image)) == pytest.approx(
        0, abs=1e-12
    )
    disparity = torch.rand(1, 1, 5, 7, dtype=torch.float64) + 0.1
    torch.testing.assert_close(disparity_smoothness(disparity, image), disparity_smoothness(7 * disparity, image))


def test_motion_field_smoothness_matches_a_loop_over_pixels():
    generator = torch.Generator().manual_seed(4)
    flow = torch.randn(2, 2, 5, 6, dtype=torch.float64, generator=generator)
    depth = 1 + torch.rand(2, 1, 5, 6, dtype=torch.float64, generator=generator)
    total_x = total_y = 0.0
    for b in range(2):
        for v in range(5):
            for u in range(6):
                if 0 < u < 5:
                    weight = math.exp(
                        -abs(float(depth[b, 0, v, u + 1] - 2 * depth[b, 0, v, u] + depth[b, 0, v, u - 1]))
                    )
                    for c in range(2):
                        total_x += (
                            abs(float(flow[b, c, v, u + 1] - 2 * flow[b, c, v, u] + flow[b, c, v, u - 1])) * weight
                        )
                if 0 < v < 4:
                    weight = math.exp(
                        -abs(float(depth[b, 0, v + 1, u] - 2 * depth[b, 0, v, u] + depth[b, 0, v - 1, u]))
                    )
                    for c in range(2):
                        total_y += (
                            abs(float(flow[b, c, v + 1, u] - 2 * flow[b, c, v, u] + flow[b, c, v - 1, u])) * weight
                        )
    expected = total_x / (2 * 2 * 5 * 4) + total_y / (2 * 2 * 3 * 6)
    assert float(motion_field_smoothness(flow, depth)) == pytest.approx(expected, rel=1e-10)


def test_motion_field_smoothness_is_zero_for_an_affine_flow():
    v, u = torch.meshgrid(torch.arange(6.0, dtype=torch.float64), torch.arange(8.0, dtype=torch.float64), indexing="ij")
    flow = torch.stack([0.5 * u - 0.25 * v + 1, 0.125 * u + 0.375 * v])[None]
    depth = torch.rand(1, 1, 6, 8, dtype=torch.float64) * 10
    assert float(motion_field_smoothness(flow, depth)) == pytest.approx(0.0, abs=1e-12)


def test_pixel_flow_is_zero_for_the_identity_warp():
    depth = torch.full((1, 1, 4, 6), 3.0, dtype=torch.float64)
    K = torch.tensor([[5.0, 0, 2.5], [0, 5.0, 1.5], [0, 0, 1]], dtype=torch.float64)
    warp = ops.inverse_warp(depth, depth, K, torch.eye(4, dtype=torch.float64)[None])
    torch.testing.assert_close(
        pixel_flow(warp.coords), torch.zeros(1, 2, 4, 6, dtype=torch.float64), atol=1e-12, rtol=0
    )


@pytest.mark.parametrize("shape", [(4, 1, 192, 640), (3, 1, 7, 9), (2, 1, 1000, 1003)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_map_mean_is_the_mean_bitwise_and_hands_back_a_broadcast_gradient(shape, dtype):
    error_map = torch.rand(shape, generator=torch.Generator().manual_seed(0), dtype=dtype)
    leaf = error_map.clone().requires_grad_()
    value = map_mean(leaf)
    seen = []
    leaf.register_hook(lambda grad: seen.append(grad))
    value.backward()
    assert torch.equal(value, error_map.mean())
    reference_leaf = error_map.clone().requires_grad_()
    reference_leaf.mean().backward()
    assert torch.equal(leaf.grad, reference_leaf.grad)
    # One value seen through strides 0: the fused ops' backward read it without a copy.
    assert seen[0].stride() == (0, 0, 0, 0)


@pytest.mark.parametrize(
    "bad",
    [
        dict(geometric_weight=-1),
        dict(eta=0),
        dict(num_scales=5),
        dict(padding_mode="wrap"),
        dict(min_depth=10, max_depth=1),
        dict(ssim_weight=1.5),
        dict(auto_mask="no"),
        dict(auto_mask_ego_motion=1),
    ],
)
def test_objective_config_refuses_out_of_range_values(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name.split("_")[0]):
        ObjectiveConfig(**bad)
    if name.startswith("auto_mask"):
        with pytest.raises(ValueError, match=f"^{name} must be true or false"):
            ObjectiveConfig(**bad)


# --- the whole objective against a direct composition of the reference operators ------------------

HEIGHT, WIDTH = 8, 12


def make_inputs(batch=2, scales=2, seed=0, dtype=torch.float64, requires_grad=False):
    generator = torch.Generator().manual_seed(seed)
    target = torch.rand(batch, 3, HEIGHT, WIDTH, dtype=dtype, generator=generator)
    sources = [torch.rand(batch, 3, HEIGHT, WIDTH, dtype=dtype, generator=generator) for _ in range(2)]
    K = torch.tensor([[10.0, 0, 5.5], [0, 10.0, 3.5], [0, 0, 1]], dtype=dtype)

    def disparities():
        return [
            (
                0.2 + 0.6 * torch.rand(batch, 1, HEIGHT >> s, WIDTH >> s, dtype=dtype, generator=generator)
            ).requires_grad_(requires_grad)
            for s in range(scales)
        ]

    target_disparities = disparities()
    source_disparities = [disparities(), disparities()]
    poses = []
    for sign in (-1, 1):
        pose = torch.eye(4, dtype=dtype).repeat(batch, 1, 1)
        pose[:, :3, 3] = torch.tensor([0.01, -0.02, 0.2 * sign], dtype=dtype) + 0.01 * torch.rand(
            batch, 3, dtype=dtype, generator=generator
        )
        poses.append(pose.requires_grad_(requires_grad))
    residuals = [
        [
            (0.01 * torch.randn(batch, 6, HEIGHT >> s, WIDTH >> s, dtype=dtype, generator=generator)).requires_grad_(
                requires_grad
            )
            for s in range(scales)
        ]
        for _ in range(2)
    ]
    return target, sources, K, target_disparities, source_disparities, poses, residuals


def direct_phase_loss(phase, config, target, sources, K, target_disparities, source_disparities, poses, residuals):
    """Eq. 14-16 written out with the pure-PyTorch references (no asanet.losses code)."""
    reference = ops.reference
    size = (HEIGHT, WIDTH)
    total = 0.0
    identity = torch.cat([reference.photometric_error(s, target) for s in sources], 1)
    for scale in range(config.num_scales):
        up = lambda x: F.interpolate(x, size=size, mode="bilinear", align_corners=False)  # noqa: E731
        depth = disp_to_depth(up(target_disparities[scale]))
        errors = {"pe_rigid": [], "ge_rigid": [], "pe_dynamic": [], "ge_dynamic": []}
        smooth_f = []
        for index, source in enumerate(sources):
            source_depth = disp_to_depth(up(source_disparities[index][scale]))
            sampled = torch.cat([source, source_depth], 1)
            kinds = {"rigid": poses[index]}
            if phase > 1:
                residual = up(residuals[index][scale])
                kinds["dynamic"] = reference.motion_field_pose(residual, poses[index][:, :3])
                flow_pose = reference.motion_field_pose(residual, poses[index][:, :3].detach())
                coords = reference.inverse_warp(depth.detach(), depth.detach(), K, flow_pose[..., :3, :]).coords
                smooth_f.append(motion_field_smoothness(pixel_flow(coords), depth.detach()))
            for kind, pose in kinds.items():
                warp = reference.inverse_warp(sampled, depth, K, pose[..., :3, :])
                errors[f"pe_{kind}"].append(reference.photometric_error(warp.warped[:, :3], target))
                errors[f"ge_{kind}"].append((warp.z - warp.warped[:, 3:]).abs() / (warp.z + warp.warped[:, 3:]))
        cat = {key: torch.cat(value, 1) if value else None for key, value in errors.items()}
        if phase == 1:
            pe, ge = cat["pe_rigid"], cat["ge_rigid"]
        elif phase == 2:
            pe, ge = cat["pe_dynamic"], cat["ge_dynamic"]
        else:  # eq. 10-11
            dynamic = (cat["pe_rigid"] > config.eta * cat["pe_dynamic"]) & (
                cat["ge_rigid"] > config.eta * cat["ge_dynamic"]
            )
            pe = torch.where(dynamic, cat["pe_dynamic"], cat["pe_rigid"])
            ge = torch.where(dynamic, cat["ge_dynamic"], cat["ge_rigid"])
        pe_min, ge_min = pe.min(1, keepdim=True).values, ge.min(1, keepdim=True).values
        auto_mask = (pe_min < identity.min(1, keepdim=True).values).to(pe.dtype)  # eq. 3
        scale_loss = (auto_mask * pe_min).mean() + config.geometric_weight * (auto_mask * ge_min).mean()
        if phase in (1, 3) and not config.auto_mask_ego_motion:  # dropped pixels train the ego-motion
            rigid = [
                reference.photometric_error(
                    reference.inverse_warp(source, depth.detach(), K, poses[index][..., :3, :]).warped, target
                )
                for index, source in enumerate(sources)
            ]
            scale_loss = scale_loss + ((1 - auto_mask) * torch.cat(rigid, 1).min(1, keepdim=True).values).mean()
        if phase in (1, 3):
            disparity = target_disparities[scale]
            image = F.interpolate(target, size=disparity.shape[-2:], mode="area")
            scale_loss = (
                scale_loss + config.disparity_smoothness_weight * disparity_smoothness(disparity, image) / 2**scale
            )
        if phase in (2, 3):
            scale_loss = scale_loss + config.motion_smoothness_weight * torch.stack(smooth_f).mean()
        total = total + scale_loss
    return total / config.num_scales


@pytest.mark.parametrize("phase", [1, 2, 3])
def test_objective_matches_the_phase_equations(phase):
    config = ObjectiveConfig(num_scales=2)
    inputs = make_inputs(scales=2, seed=phase)
    target, sources, K, target_disparities, source_disparities, poses, residuals = inputs
    result = Objective(config)(
        phase, target, sources, K, target_disparities, source_disparities, poses, residuals if phase > 1 else None
    )
    expected = direct_phase_loss(phase, config, *inputs)
    torch.testing.assert_close(result.loss, expected, rtol=1e-9, atol=1e-12)
    expected_terms = {
        1: {"photometric", "geometric", "disparity_smoothness"},
        2: {"photometric", "geometric", "motion_smoothness"},
        3: {"photometric", "geometric", "disparity_smoothness", "motion_smoothness"},
    }[phase]
    assert set(result.terms) == expected_terms
    assert result.auto_mask.shape == (2, 1, HEIGHT, WIDTH) and result.dynamic_mask.shape == (2, 2, HEIGHT, WIDTH)
    assert result.warped.shape == (2, 2, 3, HEIGHT, WIDTH)


def test_objective_gradient_matches_the_direct_equations():
    inputs = make_inputs(scales=2, seed=7, requires_grad=True)
    config = ObjectiveConfig(num_scales=2)
    leaves = [*inputs[3], *inputs[4][0], *inputs[4][1], *inputs[5], *inputs[6][0], *inputs[6][1]]
    loss = Objective(config)(3, *inputs)
    native = torch.autograd.grad(loss.loss, leaves, allow_unused=True)
    direct = torch.autograd.grad(direct_phase_loss(3, config, *inputs), leaves, allow_unused=True)
    for got, expected in zip(native, direct):
        if expected is None:
            assert got is None or float(got.abs().max()) == 0
        else:
            torch.testing.assert_close(got, expected, rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize("phase", [1, 2, 3])
def test_objective_with_dropped_pixels_training_the_ego_motion_matches_the_equations(phase):
    config = ObjectiveConfig(num_scales=2, auto_mask_ego_motion=False)
    inputs = make_inputs(scales=2, seed=20 + phase, requires_grad=True)
    target, sources, K, target_disparities, source_disparities, poses, residuals = inputs
    residuals = residuals if phase > 1 else None
    result = Objective(config)(phase, target, sources, K, target_disparities, source_disparities, poses, residuals)
    assert 0 < float(result.auto_mask.mean()) < 1, "the test needs pixels the auto-mask drops"
    torch.testing.assert_close(result.loss, direct_phase_loss(phase, config, *inputs), rtol=1e-9, atol=1e-12)
    leaves = [*target_disparities, *poses]
    got = torch.autograd.grad(result.loss, leaves, allow_unused=True)
    expected = torch.autograd.grad(direct_phase_loss(phase, config, *inputs), leaves, allow_unused=True)
    for value, reference in zip(got, expected):
        if reference is None:
            assert value is None or float(value.abs().max()) == 0
        else:
            torch.testing.assert_close(value, reference, rtol=1e-7, atol=1e-10)


def test_dropped_pixels_train_the_ego_motion_but_not_the_depth():
    """Phase 1 without the geometric term and smoothness: the depth gets the auto-masked gradient,
    the ego-motion the gradient of every pixel (the objective without the auto-mask)."""
    target, sources, K, target_disparities, _, poses, _ = make_inputs(scales=1, seed=4, requires_grad=True)
    plain = dict(num_scales=1, geometric_weight=0.0, disparity_smoothness_weight=0.0)

    def gradients(**config):
        result = Objective(ObjectiveConfig(**plain, **config))(1, target, sources, K, target_disparities, None, poses)
        return result, torch.autograd.grad(result.loss, [*target_disparities, *poses])

    spared, (depth_spared, *pose_spared) = gradients(auto_mask_ego_motion=False)
    masked, (depth_masked, *pose_masked) = gradients()
    unmasked, (_, *pose_unmasked) = gradients(auto_mask=False)
    assert 0 < float(masked.auto_mask.mean()) < 1
    torch.testing.assert_close(depth_spared, depth_masked, rtol=1e-12, atol=1e-15)
    for got, expected, other in zip(pose_spared, pose_unmasked, pose_masked):
        torch.testing.assert_close(got, expected, rtol=1e-9, atol=1e-12)
        assert not torch.allclose(got, other, rtol=1e-3, atol=0)
    torch.testing.assert_close(spared.loss, unmasked.loss, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("ssim_weight", [0.0, 0.85])
def test_phase_three_photometric_gradient_reaches_the_motion_field_only_where_it_was_selected(ssim_weight):
    """With the L1 error alone a pixel's error depends on its own warp only, so the motion field
    gets gradient exactly where M_dynamic chose it; SSIM's 3x3 window widens that by one pixel."""
    config = ObjectiveConfig(
        num_scales=1,
        geometric_weight=0.1,
        motion_smoothness_weight=0.0,
        disparity_smoothness_weight=0.0,
        ssim_weight=ssim_weight,
    )
    target, sources, K, target_disparities, source_disparities, poses, _ = make_inputs(scales=1, seed=11)
    generator = torch.Generator().manual_seed(5)
    # Residuals large enough that the motion field wins on part of the image.
    residuals = [
        [(0.05 * torch.randn(2, 6, HEIGHT, WIDTH, dtype=torch.float64, generator=generator)).requires_grad_()]
        for _ in range(2)
    ]
    result = Objective(config)(3, target, sources, K, target_disparities, source_disparities, poses, residuals)
    result.loss.backward()
    dynamic = result.dynamic_mask > 0
    assert 0 < int(dynamic.sum()) < dynamic.numel(), "the test needs both choices"
    if ssim_weight > 0:
        dynamic = F.max_pool2d(dynamic.double(), 3, stride=1, padding=1) > 0
    for source in range(2):
        gradient = residuals[source][0].grad.abs().sum(1)  # (B, H, W)
        where = gradient > 0
        assert bool(where.any())
        assert bool(dynamic[:, source][where].all()), "gradient reached a pixel where the ego-motion was chosen"


@pytest.mark.parametrize("batch", [1, 3])
def test_objective_takes_any_batch_size(batch):
    inputs = make_inputs(batch=batch, scales=4, seed=2, dtype=torch.float32)
    result = Objective()(3, *inputs)
    assert torch.isfinite(result.loss)


def test_objective_without_auto_mask_keeps_every_pixel_and_without_geometric_needs_no_source_depth():
    target, sources, K, target_disparities, _, poses, _ = make_inputs(scales=4, seed=3, dtype=torch.float32)
    result = Objective(ObjectiveConfig(geometric_weight=0.0, auto_mask=False))(
        1, target, sources, K, target_disparities, None, poses
    )
    assert float(result.auto_mask.min()) == 1.0
    assert "geometric" not in result.terms


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda args: args.__setitem__(0, 4), "phase"),
        (lambda args: args.__setitem__(7, None), "motion_residuals"),
        (lambda args: args.__setitem__(5, None), "source_disparities"),
        (lambda args: args.__setitem__(2, [args[2][0]]), "src_T_tgt"),
        (lambda args: args.__setitem__(4, args[4][:1]), "target_disparities"),
        (lambda args: args.__setitem__(1, args[1][:, :2]), "target"),
    ],
)
def test_objective_refuses_bad_inputs_naming_them(change, message):
    target, sources, K, target_disparities, source_disparities, poses, residuals = make_inputs(scales=4)
    args = [2, target, sources, K, target_disparities, source_disparities, poses, residuals]
    change(args)
    with pytest.raises((ValueError, TypeError), match=message):
        Objective()(*args)


@pytest.mark.parametrize("phase", [1, 3])
def test_objective_on_the_reference_operators_matches_the_fused_ones(phase):
    inputs = make_inputs(scales=2, seed=9, requires_grad=True)
    config = ObjectiveConfig(num_scales=2)
    leaves = [*inputs[3], *inputs[5], *inputs[6][0]]
    native = Objective(config)(phase, *inputs[:6], inputs[6] if phase > 1 else None)
    reference = Objective(config, operators=ops.reference)(phase, *inputs[:6], inputs[6] if phase > 1 else None)
    torch.testing.assert_close(native.loss, reference.loss, rtol=1e-10, atol=1e-12)
    for got, expected in zip(
        torch.autograd.grad(native.loss, leaves, allow_unused=True),
        torch.autograd.grad(reference.loss, leaves, allow_unused=True),
    ):
        if expected is not None:
            torch.testing.assert_close(got, expected, rtol=1e-8, atol=1e-10)


def test_objective_refuses_operators_without_the_four_ops():
    with pytest.raises(TypeError, match="operators must provide inverse_warp"):
        Objective(operators=object())


@pytest.mark.parametrize("phase", [1, 3])
def test_objective_warps_image_and_source_depth_as_parts_with_no_image_gradient(phase):
    """The source image (data) and its depth go to one warp as two parts, not concatenated, so
    the backward scatters a gradient into the depth alone."""
    inputs = make_inputs(scales=2, seed=4, requires_grad=True)
    calls = []

    class Recording:
        def __getattr__(self, name):
            return getattr(ops, name)

        def inverse_warp(self, src, *arguments):
            calls.append(src)
            return ops.inverse_warp(src, *arguments)

        def inverse_warp_geometric(self, src, *arguments):
            calls.append(src)
            return ops.inverse_warp_geometric(src, *arguments)

    result = Objective(ObjectiveConfig(num_scales=2), operators=Recording())(
        phase, *inputs[:6], inputs[6] if phase > 1 else None
    )
    result.loss.backward()
    view_synthesis = [src for src in calls if isinstance(src, tuple)]
    assert len(view_synthesis) == 2 * 2 * (2 if phase == 3 else 1)  # scales x sources x kinds
    for image, source_depth in view_synthesis:
        assert image.shape[1] == 3 and source_depth.shape[1] == 1
        assert not image.requires_grad and source_depth.requires_grad
