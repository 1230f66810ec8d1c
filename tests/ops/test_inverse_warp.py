"""asanet.ops.inverse_warp: geometry, gradients, determinism, bad input (docs/operators.md, inverse_warp).

The kernel against the reference on the sample inputs: test_op_samples.py."""

import math

import pytest
import torch

from asanet import ops
from asanet.ops import reference
from op_testing import (
    TOLERANCE,
    assert_all_bitwise_equal,
    assert_close,
    intrinsics,
    random_pose,
    results_for_thread_counts,
    threads,
    warp_inputs,
)


@pytest.mark.reference
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("channels", [1, 3, 5, 9])
def test_any_channel_count_matches_reference(dtype, channels):
    """Channel groups of four in the kernels: partial groups (1, 3), one full and one partial (5),
    three groups (9); 12 x 21 pixels leave a vector tail; both paddings.

    In float32 only the pixels in front of the source camera count: behind it (z at the
    reference.MIN_SOURCE_Z clamp) (u', v') = (K X')_xy / 1e-3 carries float32 rounding amplified a
    thousandfold, so two float32 implementations of the same formula differ there by about 1e-3
    (seen on an AMD EPYC: 1.1e-3 in one sample, the kernel 1.4e-3 and the reference 0.3e-3 from the
    float64 result; it passed on the Intel machines before). The float64 run checks
    those pixels."""
    src, depth, K, pose = warp_inputs(dtype, channels=channels, height=12, width=21)
    weights = torch.randn(src.shape, dtype=dtype, generator=torch.Generator().manual_seed(2))
    counted = torch.ones_like(depth)
    if dtype == torch.float32:  # z does not depend on the padding mode
        exact = reference.inverse_warp(src.double(), depth.double(), K.double(), pose[..., :3, :].double())
        counted = (exact.z > reference.MIN_SOURCE_Z).to(dtype)
        assert 0 < counted.mean() < 1  # the sample holds points behind the camera, and they are left out
    for padding_mode in ("border", "zeros"):
        def run(function, widen=False, mode=padding_mode):
            cast = (lambda tensor: tensor.double()) if widen else (lambda tensor: tensor)
            inputs = [cast(tensor).clone().requires_grad_() for tensor in (src, depth, pose)]
            warped, _, z, _ = function(inputs[0], inputs[1], cast(K), inputs[2][..., :3, :], mode)
            loss = (warped * cast(weights) * cast(counted)).sum() + (z * cast(counted)).sum()
            return [warped.detach() * cast(counted), *torch.autograd.grad(loss, inputs)]

        # float32 against the float64 evaluation on the same inputs (op_testing.assert_close).
        exact = run(reference.inverse_warp, widen=True) if dtype == torch.float32 else [None] * 4
        for native, expected, exactly in zip(run(ops.inverse_warp), run(reference.inverse_warp), exact):
            assert_close(native, expected, dtype, relative_to=expected, rtol=TOLERANCE[dtype], exact=exactly)


def test_non_contiguous_inputs():
    src, depth, K, pose = warp_inputs(torch.float64, channels=3, height=8, width=10)
    src_strided = src.permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)
    depth_strided = torch.stack([depth, 2 * depth], dim=-1).flatten(-2)[..., ::2]
    pose_strided = pose.transpose(1, 2).contiguous().transpose(1, 2)
    K_batched = K.expand(2, 3, 3)
    assert not (src_strided.is_contiguous() or depth_strided.is_contiguous() or pose_strided.is_contiguous())
    expected = ops.inverse_warp(src, depth, K, pose)
    actual = ops.inverse_warp(src_strided, depth_strided, K_batched, pose_strided)
    for a, e in zip(actual, expected):
        torch.testing.assert_close(a, e, rtol=0, atol=0)


def test_identity_pose_reproduces_source():
    src = torch.rand(2, 5, 6, 8, dtype=torch.float64)
    depth = 1 + torch.rand(2, 1, 6, 8, dtype=torch.float64)
    identity = torch.eye(4, dtype=torch.float64).expand(2, 4, 4)
    result = ops.inverse_warp(src, depth, intrinsics(6, 8, torch.float64), identity)
    torch.testing.assert_close(result.warped, src, rtol=0, atol=1e-12)
    u = torch.arange(8, dtype=torch.float64).expand(6, 8)
    torch.testing.assert_close(result.coords[:, 0], u.expand(2, 6, 8), rtol=0, atol=1e-12)
    torch.testing.assert_close(result.z, depth)
    # Border pixels land on the image edge up to round-off, so only the interior must be valid.
    assert bool((result.valid[..., 1:-1, 1:-1] == 1).all())


def test_sampling_reads_pixel_centres_at_integer_coordinates():
    # A pure translation by exactly one pixel (tx = depth / fx) samples the right neighbour.
    height, width = 4, 6
    K = torch.tensor([[10.0, 0, 2.5], [0, 10.0, 1.5], [0, 0, 1]], dtype=torch.float64)
    src = torch.arange(height * width, dtype=torch.float64).reshape(1, 1, height, width)
    depth = torch.full((1, 1, height, width), 2.0, dtype=torch.float64)
    pose = torch.eye(4, dtype=torch.float64)[None]
    pose[0, 0, 3] = 2.0 / 10.0
    result = ops.inverse_warp(src, depth, K, pose, "zeros")
    torch.testing.assert_close(result.warped[..., :-1], src[..., 1:], rtol=0, atol=1e-12)
    zeros = torch.zeros(1, 1, height, dtype=torch.float64)
    torch.testing.assert_close(result.warped[..., -1], zeros, rtol=0, atol=1e-12)
    assert bool((result.valid[..., -1] == 0).all()) and bool((result.valid[..., 1:-1, 1:-1] == 1).all())


def render_textured_plane(K, world_T_camera, height, width):
    """Renders the plane z_world = 8 - 0.3 x_world with a smooth multi-frequency texture.

    Returns the image ``(1, 1, H, W)`` and the depth ``(1, 1, H, W)`` seen by the camera.
    """
    pixels = reference.pixel_grid(height, width, torch.float64, torch.device("cpu"))
    rays = torch.linalg.inv(K) @ pixels  # camera frame, z = 1
    rotation, centre = world_T_camera[:3, :3], world_T_camera[:3, 3:]
    rays_world = rotation @ rays
    normal = torch.tensor([[0.3, 0.0, 1.0]], dtype=torch.float64)  # plane: n . X = 8
    scale = (8.0 - normal @ centre) / (normal @ rays_world)  # X = centre + scale * ray_world
    points = centre + scale * rays_world
    x, y = points[0], points[1]
    texture = (
        0.5
        + 0.2 * torch.sin(1.1 * x + 0.4) * torch.cos(0.9 * y)
        + 0.15 * torch.sin(2.7 * x - 1.9 * y)
        + 0.1 * torch.cos(4.3 * x + 3.1 * y + 1.0)
    )
    return texture.reshape(1, 1, height, width), scale.reshape(1, 1, height, width)  # depth = z since ray z = 1


def test_warping_the_rendered_source_view_reproduces_the_target():
    height, width = 48, 64
    K = torch.tensor([[50.0, 0, 31.7], [0, 50.0, 23.4], [0, 0, 1]], dtype=torch.float64)
    world_T_target = torch.eye(4, dtype=torch.float64)
    world_T_source = torch.eye(4, dtype=torch.float64)
    world_T_source[:3] = random_pose((), torch.float64, rotation_scale=0.03, translation_scale=0.0)
    world_T_source[:3, 3] = torch.tensor([0.25, -0.05, 0.6], dtype=torch.float64)
    target, target_depth = render_textured_plane(K, world_T_target, height, width)
    source, _ = render_textured_plane(K, world_T_source, height, width)
    src_T_tgt = torch.linalg.inv(world_T_source) @ world_T_target

    result = ops.inverse_warp(source.expand(1, 3, height, width), target_depth, K, src_T_tgt[None])
    valid = result.valid.bool()
    assert valid.float().mean() > 0.7
    warped_error = reference.photometric_error(result.warped, target.expand(1, 3, height, width))[valid]
    identity_error = reference.photometric_error(
        source.expand(1, 3, height, width), target.expand(1, 3, height, width)
    )[valid]
    assert warped_error.mean() < 0.05 * identity_error.mean()
    assert (result.warped[0, 0] - target[0, 0])[valid[0, 0]].abs().median() < 5e-3


@pytest.mark.parametrize("pose_kind", ["global", "per_pixel"])
def test_bitwise_deterministic_across_runs_and_thread_counts(pose_kind):
    def run():
        src, depth, K, pose = warp_inputs(torch.float32, pose_kind, batch=2, channels=4, height=40, width=56)
        src, depth, pose = (t.requires_grad_() for t in (src, depth, pose))
        warped, coords, z, valid = ops.inverse_warp(src, depth, K, pose)
        (warped.square().sum() + coords.sum() * 1e-3 + z.sum()).backward()
        return [warped, coords, z, valid, src.grad, depth.grad, pose.grad]

    assert_all_bitwise_equal(results_for_thread_counts(run))


@pytest.mark.parametrize("channels", [3, 4, 6])
def test_per_image_and_per_row_forward_agree_bitwise(channels):
    """One batch element on 2 threads is split by rows (taps gathered); on 1 thread it is one
    task with a pixel-major copy of the image (float with AVX2). Same values, bit for bit."""
    inputs = warp_inputs(torch.float32, "global", channels=channels, height=20, width=37)
    src, depth, pose = (tensor[1:].clone() for tensor in (inputs[0], inputs[1], inputs[3]))  # partly behind the camera
    K = inputs[2]
    src[0, 0, 3, 4] = math.nan  # a NaN in the image reaches only the samples whose taps read it
    for padding_mode in ("border", "zeros"):
        results = results_for_thread_counts(
            lambda mode=padding_mode: ops.inverse_warp(src, depth, K, pose, mode), counts=(1, 2)
        )
        assert_all_bitwise_equal(results)
        expected = reference.inverse_warp(src, depth, K, pose[:, :3], padding_mode)
        assert torch.equal(results[0][0].isnan(), expected.warped.isnan())


@pytest.mark.reference
def test_non_finite_depth_propagates_as_nan():
    src, depth, K, pose = warp_inputs(torch.float32)
    depth[0, 0, 2, 3] = math.nan
    depth[0, 0, 4, 5] = math.inf
    src.requires_grad_()
    result = ops.inverse_warp(src, depth, K, pose)
    assert bool(result.warped[0, :, 2, 3].isnan().all())
    assert result.valid[0, 0, 2, 3] == 0
    finite = torch.ones_like(depth, dtype=torch.bool)
    finite[0, 0, 2, 3] = finite[0, 0, 4, 5] = False
    assert bool(result.warped.isfinite()[finite.expand_as(src)].all())
    result.warped.sum().backward()  # must not read out of bounds or crash
    assert src.grad.shape == src.shape


@pytest.mark.reference
def test_huge_coordinates_do_not_overflow():
    src = torch.rand(1, 2, 5, 6)
    depth = torch.ones(1, 1, 5, 6)
    for axis, offset in [(0, 1e30), (1, -1e30), (2, -1e30)]:
        pose = torch.eye(4)[None]
        pose[0, axis, 3] = offset
        for padding_mode in ("border", "zeros"):
            result = ops.inverse_warp(src, depth, intrinsics(5, 6, torch.float32), pose, padding_mode)
            assert bool(result.warped.isfinite().all()) and bool((result.valid == 0).all())


def good_inputs():
    K = torch.tensor([[5.0, 0, 3.0], [0, 5.0, 2.0], [0, 0, 1]])
    return dict(src=torch.rand(2, 3, 4, 6), depth=torch.ones(2, 1, 4, 6), K=K, src_T_tgt=torch.eye(4).expand(2, 4, 4))


@pytest.mark.parametrize(
    "change, error, pattern",
    [
        (dict(src=torch.rand(3, 4, 6)), ValueError, "src must have 4 dimensions"),
        (dict(src=[1.0]), TypeError, "src must be a torch.Tensor"),
        (dict(src=torch.zeros(2, 3, 4, 6, dtype=torch.int64)), TypeError, "src must be float32 or float64"),
        (dict(src=torch.zeros(2, 3, 4, 6, dtype=torch.float16)), TypeError, "src must be float32 or float64"),
        (dict(src=torch.zeros(2, 0, 4, 6)), ValueError, "src must not be empty"),
        (dict(src=torch.zeros(2, 3, 1, 6)), ValueError, "src must be at least 2x2"),
        (dict(depth=torch.ones(2, 1, 4, 5)), ValueError, r"depth must have shape \(2, 1, 4, 6\)"),
        (dict(depth=torch.ones(3, 1, 4, 6)), ValueError, "depth must have shape"),
        (dict(depth=torch.ones(2, 1, 4, 6, dtype=torch.float64)), TypeError, "depth has dtype torch.float64"),
        (dict(K=torch.eye(4)), ValueError, r"K must have shape \(3, 3\)"),
        (dict(K=torch.eye(3).expand(3, 3, 3)), ValueError, r"K must have shape \(2, 3, 3\)"),
        (dict(K=torch.zeros(3, 3)), ValueError, "K must be invertible"),
        (dict(src_T_tgt=torch.eye(4)), ValueError, "src_T_tgt must have 3 or 5 dimensions"),
        (dict(src_T_tgt=torch.eye(4)[:3].expand(3, 3, 4)), ValueError, r"src_T_tgt must have shape \(2, 3, 4\)"),
        (dict(src_T_tgt=torch.zeros(2, 4, 3)), ValueError, "src_T_tgt must have shape"),
        (dict(src_T_tgt=torch.zeros(2, 4, 5, 3, 4)), ValueError, r"src_T_tgt must have shape \(2, 4, 6, 3, 4\)"),
        (dict(src_T_tgt=torch.zeros(2, 4, 6, 2, 4)), ValueError, r"src_T_tgt must have shape \(2, 4, 6, 3, 4\)"),
        (dict(padding_mode="reflection"), ValueError, "padding_mode must be one of"),
    ],
)
def test_bad_input_is_rejected(change, error, pattern):
    arguments = good_inputs()
    arguments.update(change)
    with pytest.raises(error, match=pattern):
        ops.inverse_warp(**arguments)


@pytest.mark.parametrize("side", [46341, 46340])
def test_too_many_float32_pixels_are_rejected(side):
    """46341 x 46341 > 2^31 - 1 pixels; 46340 x 46340 is not, but with the 5-pixel margin of the
    padded planes the kernels index, 46345 x 46345 is: int32 tap indices would overflow
    (expanded tensors: no memory)."""
    huge = torch.zeros(1, 1, 1, 1).expand(1, 1, side, side)
    K = torch.tensor([[5.0, 0, 3.0], [0, 5.0, 2.0], [0, 0, 1]])
    with pytest.raises(ValueError, match=r"src must have at most 2147483647 pixels with a 5-pixel margin \(\(H \+ 5\)"):
        ops.inverse_warp(huge, huge, K, torch.eye(4).expand(1, 4, 4))
    with pytest.raises(ValueError, match="asanet.inverse_warp: src must have at most 2147483647 pixels"):  # the op too
        torch.ops.asanet.inverse_warp([huge], huge, K.expand(1, 3, 3), torch.eye(4)[:3].expand(1, 3, 4), "border")


def test_mixed_devices_are_rejected():
    arguments = good_inputs()
    arguments["depth"] = arguments["depth"].to("meta")
    with pytest.raises(ValueError, match="depth is on meta but src is on cpu"):
        ops.inverse_warp(**arguments)


@pytest.mark.reference
@pytest.mark.parametrize("used", ["warped", "coords", "z"])
def test_gradients_from_a_single_output(used):
    # The unused outputs reach the kernel as empty gradients (read as zeros), not zero tensors.
    src, depth, K, pose = warp_inputs(torch.float64, "global")

    def gradients(function):
        inputs = [tensor.clone().requires_grad_() for tensor in (src, depth, pose)]
        output = getattr(function(inputs[0], inputs[1], K, inputs[2]), used)
        (output * torch.linspace(-1, 1, output.numel(), dtype=output.dtype).view_as(output)).sum().backward()
        return [tensor.grad for tensor in inputs]

    for native, expected in zip(gradients(ops.inverse_warp), gradients(reference.inverse_warp)):
        expected = torch.zeros_like(native) if expected is None else expected
        assert_close(native, expected, torch.float64, relative_to=expected, rtol=TOLERANCE[torch.float64])


@pytest.mark.parametrize("pose_kind", ["global", "per_pixel"])
def test_opcheck_backward(pose_kind):
    src, depth, K, pose = warp_inputs(torch.float64, pose_kind, height=5, width=6)
    warped, coords, z, _ = ops.inverse_warp(src, depth, K, pose)
    grads = [torch.randn_like(t) for t in (warped, coords, z)]
    empty = src.new_empty((0,))
    for output_mask in ([True, True, True], [False, True, False]):
        torch.library.opcheck(
            torch.ops.asanet._inverse_warp_backward.default,
            ([grads[0]], grads[1], grads[2], [src], depth, K.expand(2, 3, 3), pose, "zeros", output_mask),
        )
    # Empty output gradients stand for zeros.
    torch.library.opcheck(
        torch.ops.asanet._inverse_warp_backward.default,
        ([grads[0]], empty, empty, [src], depth, K.expand(2, 3, 3), pose, "border", [True, True, True]),
    )
    # Parts of src: a gradient for some of them, an unused output of one of them.
    parts = list(src.split([2, 1], dim=1))
    for output_mask in ([False, True, True, True], [True, False, False, True], [False, False, True, False]):
        torch.library.opcheck(
            torch.ops.asanet._inverse_warp_backward.default,
            ([grads[0][:, :2], empty], grads[1], grads[2], parts, depth, K.expand(2, 3, 3), pose, "zeros",
             output_mask),
        )


# -- src as a sequence of parts -------------------------------------------------------------------


def warp_both_forms(dtype, pose_kind, padding_mode, split, part_grads, depth_grad=True, pose_grad=True, **shape):
    """Outputs and gradients of the one-tensor form and of the same channels split into parts
    (``split``: channel counts), with gradients for the parts flagged in ``part_grads``."""
    src, depth, K, pose = warp_inputs(dtype, pose_kind, channels=sum(split), **shape)
    weights = torch.randn(src.shape, dtype=dtype, generator=torch.Generator().manual_seed(3))

    def run(as_parts):
        depth_leaf = depth.clone().requires_grad_(depth_grad)
        pose_leaf = pose.clone().requires_grad_(pose_grad)
        if as_parts:
            parts = [part.clone().requires_grad_(g) for part, g in zip(src.split(split, dim=1), part_grads)]
            warped, coords, z, valid = ops.inverse_warp(parts, depth_leaf, K, pose_leaf, padding_mode)
            assert isinstance(warped, tuple) and len(warped) == len(split)
            warped = torch.cat(warped, 1)
            leaves = [*parts, depth_leaf, pose_leaf]
        else:
            source = src.clone().requires_grad_()
            warped, coords, z, valid = ops.inverse_warp(source, depth_leaf, K, pose_leaf, padding_mode)
            leaves = [source, depth_leaf, pose_leaf]
        loss = (warped * weights).sum() + z.sum() + 1e-3 * coords.sum()
        wanted = [leaf for leaf in leaves if leaf.requires_grad]
        gradients = dict(zip([id(leaf) for leaf in wanted], torch.autograd.grad(loss, wanted)))
        found = [gradients.get(id(leaf)) for leaf in leaves]
        if not as_parts:  # the one tensor's gradient, split like the parts
            found = [*found[0].split(split, dim=1), *found[1:]]
        return [warped.detach(), coords, z, valid, *found]

    return run(False), run(True)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("pose_kind, padding_mode", [("global", "border"), ("per_pixel", "zeros")])
@pytest.mark.parametrize("split, part_grads", [
    ((3, 1), (False, True)),           # the training step: image without gradient, source depth with
    ((3, 1), (True, True)),
    ((1, 1, 1, 1), (True, False, True, False)),
    ((2, 5), (True, True)),            # parts across the kernels' groups of four channels
    ((4, 1, 4), (False, True, True)),
    ((5,), (True,)),                   # a list of one tensor
])
def test_parts_match_the_single_tensor_bitwise(dtype, pose_kind, padding_mode, split, part_grads):
    """Sampling the parts of a sequence is sampling the channels of one tensor: outputs and the
    gradients of the parts that ask for one are the single-tensor form's, bit for bit; the other
    parts get none."""
    single, parts = warp_both_forms(dtype, pose_kind, padding_mode, split, part_grads, height=13, width=37)
    assert len(single) == len(parts) == 4 + len(split) + 2  # outputs, part gradients, depth and pose gradients
    for index, (expected, got) in enumerate(zip(single, parts)):
        if 4 <= index < 4 + len(split) and not part_grads[index - 4]:
            assert got is None, index
        else:
            assert torch.equal(got, expected), index


@pytest.mark.parametrize("split, part_grads", [((3, 1), (False, True)), ((4,), (True,)), ((4, 1), (True, True))])
def test_each_batch_element_is_warped_as_if_alone(split, part_grads):
    """With one thread, that thread takes every image of the batch in turn, reusing its scratch
    (the pixel-major copies of the image and of its gradient). Each image's outputs and gradients
    are then those of a call with that image alone, bit for bit: nothing is left over from the one
    before. The large gradients of image 0 would show in image 1 if its scatter were not cleared."""
    src, depth, K, pose = warp_inputs(torch.float32, "global", batch=4, channels=sum(split), height=19, width=45)
    weights = torch.randn(src.shape, generator=torch.Generator().manual_seed(5))
    weights[0] *= 1e4

    def run(images: slice):
        parts = [part[images].clone().requires_grad_(g) for part, g in zip(src.split(split, dim=1), part_grads)]
        depth_leaf, pose_leaf = depth[images].clone().requires_grad_(), pose[images].clone().requires_grad_()
        warped, coords, z, valid = ops.inverse_warp(parts, depth_leaf, K, pose_leaf)
        image = torch.cat(warped, 1)
        (image * weights[images]).sum().add(z.sum()).backward()
        wanted = [part.grad for part, g in zip(parts, part_grads) if g]
        return [image.detach(), coords, z, valid, *wanted, depth_leaf.grad, pose_leaf.grad]

    with threads(1):
        batched = run(slice(None))
        alone = [run(slice(b, b + 1)) for b in range(4)]
    for index, together in enumerate(batched):
        assert torch.equal(together, torch.cat([one[index] for one in alone])), index


@pytest.mark.parametrize("pose_kind", ["global", "per_pixel"])
def test_parts_are_bitwise_deterministic_across_thread_counts(pose_kind):
    def run():
        _, parts = warp_both_forms(torch.float32, pose_kind, "border", (3, 1), (False, True), batch=3, height=24,
                                   width=45)
        return [tensor for tensor in parts if tensor is not None]

    assert_all_bitwise_equal(results_for_thread_counts(run))


def test_parts_without_gradients_get_none_from_the_backward_op():
    """The backward op returns empty gradients for the parts (and inputs) not asked for, and
    computes nothing for src when no part is asked for."""
    src, depth, K, pose = warp_inputs(torch.float64, height=5, width=6)
    image, source_depth = src[:, :2].contiguous(), src[:, 2:].contiguous()
    warped, coords, z, _ = torch.ops.asanet.inverse_warp([image, source_depth], depth, K.expand(2, 3, 3), pose,
                                                         "border")
    grads = [torch.ones_like(part) for part in warped]
    arguments = (grads, coords, z, [image, source_depth], depth, K.expand(2, 3, 3), pose, "border")
    (grad_image, grad_depth_part), grad_depth, grad_pose = torch.ops.asanet._inverse_warp_backward(
        *arguments, [False, True, True, False])
    assert grad_image.numel() == 0 and grad_pose.numel() == 0
    assert grad_depth_part.shape == source_depth.shape and grad_depth.shape == depth.shape
    (grad_image, grad_depth_part), grad_depth, grad_pose = torch.ops.asanet._inverse_warp_backward(
        *arguments, [False, False, True, True])
    assert grad_image.numel() == 0 and grad_depth_part.numel() == 0 and grad_pose.shape == pose.shape


@pytest.mark.reference
def test_parts_match_the_reference():
    src, depth, K, pose = warp_inputs(torch.float64, "per_pixel", channels=4, height=9, width=14)
    parts = src.split([3, 1], dim=1)

    def run(function):
        leaves = [parts[0], parts[1].clone().requires_grad_(), depth.clone().requires_grad_(),
                  pose.clone().requires_grad_()]
        (image, sampled), coords, z, _ = function(tuple(leaves[:2]), leaves[2], K, leaves[3][..., :3, :], "zeros")
        loss = (image * image).sum() + (sampled * z).sum() + 1e-3 * coords.sum()
        return [image.detach(), sampled.detach(), *torch.autograd.grad(loss, leaves[1:])]

    for native, expected in zip(run(ops.inverse_warp), run(reference.inverse_warp)):
        assert_close(native, expected, torch.float64, relative_to=expected, rtol=TOLERANCE[torch.float64])


def test_sequence_form_returns_a_tuple_like_the_input():
    src, depth, K, pose = warp_inputs(torch.float32, height=5, width=6)
    assert isinstance(ops.inverse_warp(src, depth, K, pose).warped, torch.Tensor)
    for container in (list, tuple):
        warped = ops.inverse_warp(container([src, depth]), depth, K, pose).warped
        assert isinstance(warped, tuple) and [w.shape[1] for w in warped] == [3, 1]
        (only,) = ops.inverse_warp(container([src]), depth, K, pose).warped
        assert torch.equal(only, ops.inverse_warp(src, depth, K, pose).warped)


@pytest.mark.parametrize(
    "src, error, pattern",
    [
        ([], ValueError, "asanet.inverse_warp: src must be a tensor or a non-empty sequence of tensors, got an empty"),
        ((torch.rand(2, 3, 4, 6), torch.rand(2, 1, 4, 5)), ValueError,
         r"asanet.inverse_warp: src\[1\] must have shape \(2, \*, 4, 6\) \(B, \*, H, W\) like src\[0\]"),
        ((torch.rand(2, 3, 4, 6), torch.rand(2, 1, 4, 6).double()), TypeError,
         r"src\[1\] has dtype torch.float64 but src\[0\] has torch.float32"),
        ([torch.rand(2, 3, 4, 6), 1.0], TypeError, r"src\[1\] must be a torch.Tensor, got float"),
        ([torch.rand(2, 3, 4, 6), torch.rand(2, 4, 6)], ValueError, r"src\[1\] must have 4 dimensions"),
        ([torch.rand(2, 3, 1, 6), torch.rand(2, 1, 1, 6)], ValueError, r"src\[0\] must be at least 2x2"),
        ([torch.zeros(2, 3, 1, 6)], ValueError, r"asanet.inverse_warp: src must be at least 2x2"),
    ],
)
def test_bad_parts_are_rejected(src, error, pattern):
    arguments = good_inputs()
    arguments["src"] = src
    with pytest.raises(error, match=pattern):
        ops.inverse_warp(**arguments)


def test_backward_reads_strided_and_broadcast_gradients_as_their_contiguous_copies():
    """Gradients are read in place where their rows are contiguous (a channel slice), one value
    broadcast everywhere (the gradient of a sum) as one row: bitwise the same as contiguous."""
    src, depth, K, pose = warp_inputs(torch.float32, channels=4, height=9, width=21)
    parts = [src[:, :3].contiguous(), src[:, 3:].contiguous()]
    K = K.expand(2, 3, 3)
    warped, coords, z, _ = torch.ops.asanet.inverse_warp(parts, depth, K, pose, "border")
    wide = torch.randn(2, 6, 9, 21)
    layouts = [
        ([wide[:, 1:4], wide[:, 5:6]], wide[:, 2:4], wide[:, 4:5]),  # channel slices
        ([torch.tensor(0.5).expand_as(warped[0]), torch.tensor(-2.0).expand_as(warped[1])],
         torch.tensor(0.25).expand_as(coords), torch.tensor(1.5).expand_as(z)),  # broadcast values
        ([wide[:, :3].transpose(2, 3).contiguous().transpose(2, 3), wide[:, 3:4]], wide[:, :2], wide[:, 5:]),
    ]
    for grad_warped, grad_coords, grad_z in layouts:
        def backward(gw, gc, gz):
            return torch.ops.asanet._inverse_warp_backward(gw, gc, gz, parts, depth, K, pose, "border",
                                                          [True, True, True, True])

        got = backward(grad_warped, grad_coords, grad_z)
        expected = backward([g.contiguous() for g in grad_warped], grad_coords.contiguous(), grad_z.contiguous())
        for a, b in zip([*got[0], *got[1:]], [*expected[0], *expected[1:]]):
            assert torch.equal(a, b)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_intrinsics_are_read_with_their_strides(dtype):
    """K is read in place (csrc/ops/common/checks.h, intrinsics_entries): a transposed, a sliced
    and a per-element K give bitwise what their contiguous copies give."""
    src, depth, K, pose = warp_inputs(dtype, height=8, width=10)
    per_element = torch.stack([K, K * torch.tensor([1.1, 1.0, 1.0], dtype=dtype)[:, None]])
    larger = torch.zeros(5, 7, dtype=dtype)
    larger[1:4, 2:5] = K
    views = {
        "transposed": (K.t().contiguous().t(), K),
        "sliced": (larger[1:4, 2:5], K),
        "per element, channels-last": (per_element.transpose(1, 2).contiguous().transpose(1, 2), per_element),
    }
    for name, (view, copy) in views.items():
        assert not view.is_contiguous(), name
        actual = ops.inverse_warp(src, depth, view, pose)
        expected = ops.inverse_warp(src, depth, copy.contiguous(), pose)
        for a, e in zip(actual, expected):
            assert torch.equal(a, e), name
