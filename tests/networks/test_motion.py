"""MotionNet: outputs, zero-initialised motion field, VO path, gradients, bad input."""

import pytest
import torch

import asanet.networks as networks
from asanet import geometry
from network_testing import HEIGHT, WIDTH


def test_forward_shapes_and_zero_initial_residual(motion_net, image_pair):
    src_T_tgt, pose_vector, residuals = motion_net.eval()(*image_pair)
    assert src_T_tgt.shape == (2, 4, 4) and pose_vector.shape == (2, 6)
    torch.testing.assert_close(src_T_tgt, geometry.pose_vector_to_matrix(pose_vector))
    assert torch.equal(src_T_tgt[:, 3], torch.tensor([[0.0, 0.0, 0.0, 1.0]] * 2))
    assert bool(pose_vector.abs().max() > 0)
    assert len(residuals) == 4
    for scale, residual in enumerate(residuals):
        assert residual.shape == (2, 6, HEIGHT // 2**scale, WIDTH // 2**scale)
        assert bool((residual == 0).all())


def test_zero_residual_motion_field_equals_ego_motion_everywhere(motion_net, image_pair):
    with torch.no_grad():
        src_T_tgt, _, residuals = motion_net.eval()(*image_pair)
    for residual in residuals:
        per_pixel = networks.motion_field_src_T_tgt(residual, src_T_tgt, image_size=(HEIGHT, WIDTH))
        assert per_pixel.shape == (2, HEIGHT, WIDTH, 3, 4)
        assert torch.equal(per_pixel, src_T_tgt[:, None, None, :3].expand_as(per_pixel))


@pytest.mark.isa  # two paths through oneDNN's convolutions
def test_ego_motion_path_matches_full_forward(motion_net, image_pair):
    with torch.no_grad():
        full = motion_net.eval()(*image_pair)
        vo = motion_net.ego_motion(*image_pair)
    torch.testing.assert_close(vo[0], full[0])
    torch.testing.assert_close(vo[1], full[1])


def test_attention_maps_one_per_block(motion_net, image_pair):
    with torch.no_grad():
        maps = motion_net.eval().attention_maps(*image_pair)
    assert len(maps) == 8 and maps[0].shape == (2, 2, HEIGHT // 4, WIDTH // 4)


def assert_all_gradients_nonzero(modules, label):
    for name, module in modules.items():
        for parameter_name, parameter in module.named_parameters():
            assert parameter.grad is not None, f"{label}: no gradient reaches {name}.{parameter_name}"
            assert bool(parameter.grad.abs().sum() > 0), f"{label}: zero gradient at {name}.{parameter_name}"


def weighted_sum(tensors, generator):
    return sum((torch.randn(t.shape, generator=generator) * t).sum() for t in tensors)


def small_pair(seed):
    generator = torch.Generator().manual_seed(seed)
    return torch.rand(1, 3, 64, 64, generator=generator), torch.rand(1, 3, 64, 64, generator=generator)


def test_phase1_gradients_reach_depth_encoder_and_ego_decoder():
    torch.manual_seed(3)
    depth_net, motion_net = networks.DepthNet(18).train(), networks.MotionNet(18).train()
    generator = torch.Generator().manual_seed(4)
    target, source = small_pair(7)
    _, pose_vector = motion_net.ego_motion(target, source)
    loss = weighted_sum(depth_net(target), generator) + 100.0 * weighted_sum([pose_vector], generator)
    loss.backward()
    assert_all_gradients_nonzero(
        {"depth_net": depth_net, "encoder": motion_net.encoder, "ego_motion_decoder": motion_net.ego_motion_decoder},
        "phase 1",
    )


def both_roles(per_role):
    """The residuals of every role and scale of a motion-field decoder's output, as one list."""
    return [residual for per_scale in per_role for residual in per_scale]


def test_phase2_gradients_reach_motion_field_decoder():
    torch.manual_seed(5)
    motion_net = networks.MotionNet(18).train()
    generator = torch.Generator().manual_seed(6)
    target, source = small_pair(8)
    with torch.no_grad():  # phase 2 freezes the encoder
        _, dynamic_features = motion_net.encoder(torch.cat([target, source], dim=1))
    decoder = motion_net.motion_field_decoder
    # At initialisation (zero output layers) the output layers themselves receive gradients ...
    weighted_sum(both_roles(decoder(dynamic_features)), generator).backward()
    for output_conv in decoder.decoder.output_convs:
        assert bool(output_conv[1].weight.grad.abs().sum() > 0)
    # ... and once they have moved off zero, every motion-field parameter does.
    decoder.zero_grad()
    with torch.no_grad():
        for output_conv in decoder.decoder.output_convs:
            output_conv[1].weight.normal_(std=0.01)
    weighted_sum(both_roles(decoder(dynamic_features)), generator).backward()
    assert_all_gradients_nonzero({"motion_field_decoder": decoder}, "phase 2")


def test_vo_path_takes_32_pixel_images_but_full_forward_needs_64(motion_net):
    pair = torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)
    assert motion_net.eval().ego_motion(*pair)[0].shape == (1, 4, 4)
    with pytest.raises(ValueError, match="at least 64"):
        motion_net(*pair)


@pytest.mark.parametrize(
    "target_shape, source_shape, message",
    [
        ((1, 4, 64, 96), (1, 4, 64, 96), "target must have 3 channels"),
        ((1, 3, 64, 96), (1, 1, 64, 96), "source must have 3 channels"),
        ((1, 3, 48, 96), (1, 3, 48, 96), "multiples of 32"),
        ((1, 3, 64, 80), (1, 3, 64, 80), "multiples of 32"),
        ((1, 3, 64, 96), (1, 3, 64, 128), "target and source must have the same shape"),
        ((2, 3, 64, 96), (1, 3, 64, 96), "target and source must have the same shape"),
    ],
)
def test_bad_pairs_raise(motion_net, target_shape, source_shape, message):
    target, source = torch.rand(target_shape), torch.rand(source_shape)
    with pytest.raises(ValueError, match=message):
        motion_net(target, source)
    with pytest.raises(ValueError, match=message):
        motion_net.ego_motion(target, source)


@pytest.mark.parametrize(
    "source, error, message",
    [
        (torch.rand(1, 3, HEIGHT, WIDTH, dtype=torch.float64), TypeError,
         "source has dtype torch.float64 but target has torch.float32"),
        (torch.rand(1, 3, HEIGHT, WIDTH, device="meta"), ValueError, "source is on meta but target is on cpu"),
        (torch.zeros(1, 3, HEIGHT, WIDTH, dtype=torch.uint8), TypeError,
         "source must be a floating-point torch.Tensor, got dtype"),
        (torch.rand(1, 3, HEIGHT, WIDTH).numpy(), TypeError, "source must be a torch.Tensor, got ndarray"),
    ],
)
def test_pairs_of_wrong_dtype_or_device_raise(motion_net, source, error, message):
    # The ops' rule: TypeError for type and dtype, ValueError for device.
    target = torch.rand(1, 3, HEIGHT, WIDTH)
    with pytest.raises(error, match=message):
        motion_net.ego_motion(target, source)


@pytest.mark.isa  # the warp kernel's per-pixel and global paths
def test_zero_residual_warp_equals_rigid_warp(motion_net, image_pair):
    from asanet.ops import inverse_warp

    target, source = image_pair
    with torch.no_grad():
        src_T_tgt, _, residuals = motion_net.eval()(target, source)
    # A pose large enough to move pixels, composed with the network's (small) ego-motion.
    offset = geometry.pose_vector_to_matrix(torch.tensor([[0.01, -0.02, 0.005, 0.3, -0.1, 0.2]]))
    src_T_tgt = offset @ src_T_tgt
    depth = torch.full((2, 1, HEIGHT, WIDTH), 5.0)
    K = torch.tensor([[50.0, 0.0, WIDTH / 2 - 0.5], [0.0, 50.0, HEIGHT / 2 - 0.5], [0.0, 0.0, 1.0]])
    per_pixel = networks.motion_field_src_T_tgt(residuals[2], src_T_tgt, image_size=(HEIGHT, WIDTH))
    rigid = inverse_warp(source, depth, K, src_T_tgt)
    field = inverse_warp(source, depth, K, per_pixel)
    torch.testing.assert_close(field.coords, rigid.coords, rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(field.warped, rigid.warped, rtol=1e-5, atol=1e-4)
    assert bool((rigid.coords[:, 0] - torch.arange(WIDTH).float()).abs().max() > 1.0)
