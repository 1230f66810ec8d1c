"""ASA block and ASANet encoder: the batched pass equals two explicit weight-sharing paths."""

import copy

import pytest
import torch

import asanet.networks as networks
from asanet.networks.resnet import normalise_images
from network_testing import HEIGHT, WIDTH, randomise_batch_norm


def two_path_reference(encoder: networks.ASANetEncoder, images: torch.Tensor):
    """Paper §3.1 written path by path, with no batching, for comparison."""
    stem = encoder.relu(encoder.bn1(encoder.conv1(normalise_images(images))))
    static = dynamic = encoder.maxpool(stem)
    statics, dynamics, masks = [stem], [stem], []
    for layer in (encoder.layer1, encoder.layer2, encoder.layer3, encoder.layer4):
        for asa in layer:
            residual_static, residual_dynamic = asa.block.residual(static), asa.block.residual(dynamic)
            mask_static, mask_dynamic = asa.attention(residual_static), asa.attention(residual_dynamic)
            static, dynamic = (
                torch.relu(
                    asa.block.shortcut(static) + mask_static * residual_static + mask_dynamic * residual_dynamic
                ),
                torch.relu(
                    asa.block.shortcut(dynamic)
                    + (1 - mask_static) * residual_static
                    + (1 - mask_dynamic) * residual_dynamic
                ),
            )
            masks.append(torch.cat([mask_static, mask_dynamic], dim=1))
        statics.append(static)
        dynamics.append(dynamic)
    return statics, dynamics, masks


@pytest.fixture(scope="module")
def encoder():
    torch.manual_seed(2)
    model = networks.ASANetEncoder(18, num_input_images=2)
    randomise_batch_norm(model)
    return model.eval()


@pytest.mark.isa  # convolutions of two batch sizes
def test_batched_pass_matches_two_explicit_paths(encoder):
    # In float64: the batched and the unbatched convolutions sum in different orders (the kernel
    # oneDNN picks depends on the batch and the CPU's ISA), and float32 rounding, amplified
    # through eight blocks, would decide the test rather than the algebra being checked.
    encoder = copy.deepcopy(encoder).double()
    images = torch.rand(2, 6, HEIGHT, WIDTH, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    with torch.no_grad():
        statics, dynamics, masks = encoder(images, return_attention=True)
        expected_statics, expected_dynamics, expected_masks = two_path_reference(encoder, images)
    for got, want in zip(statics + dynamics + masks, expected_statics + expected_dynamics + expected_masks):
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)


def test_feature_and_attention_shapes_and_ranges(encoder):
    images = torch.rand(2, 6, HEIGHT, WIDTH)
    with torch.no_grad():
        statics, dynamics, masks = encoder(images, return_attention=True)
    expected_shapes = [
        (2, c, HEIGHT // 2 ** (k + 1), WIDTH // 2 ** (k + 1)) for k, c in enumerate(encoder.num_channels)
    ]
    assert [tuple(f.shape) for f in statics] == expected_shapes
    assert [tuple(f.shape) for f in dynamics] == expected_shapes
    assert statics[0] is dynamics[0]  # the stem feeds both paths
    for static, dynamic in zip(statics[1:], dynamics[1:]):
        assert bool((static >= 0).all()) and bool((dynamic >= 0).all())
        assert not torch.allclose(static, dynamic)  # the attention separates the paths
    block_strides = [4, 4, 8, 8, 16, 16, 32, 32]
    assert [tuple(m.shape) for m in masks] == [(2, 2, HEIGHT // s, WIDTH // s) for s in block_strides]
    for mask in masks:
        assert bool(((mask > 0) & (mask < 1)).all())


def test_paths_share_one_parameter_set():
    encoder = networks.ASANetEncoder(18, num_input_images=2)
    plain = networks.ResNetEncoder(18, num_input_images=2)
    attention = sum(p.numel() for n, p in encoder.named_parameters() if ".attention." in n)
    total = sum(p.numel() for p in encoder.parameters())
    assert total == sum(p.numel() for p in plain.parameters()) + attention
    assert 0 < attention < 0.01 * total
    with torch.device("meta"):
        encoder50 = networks.ASANetEncoder(50, num_input_images=2)
        plain50 = networks.ResNetEncoder(50, num_input_images=2)
    attention50 = sum(p.numel() for n, p in encoder50.named_parameters() if ".attention." in n)
    assert sum(p.numel() for p in encoder50.parameters()) == sum(p.numel() for p in plain50.parameters()) + attention50
    assert attention50 < 0.01 * sum(p.numel() for p in plain50.parameters())


def test_a_shared_weight_changes_both_paths(encoder):
    images = torch.rand(1, 6, HEIGHT, WIDTH, generator=torch.Generator().manual_seed(1))
    block = encoder.layer3[1]
    with torch.no_grad():
        statics, dynamics = encoder(images)
        original = block.block.conv2.weight.clone()
        block.block.conv2.weight.mul_(1.5)
        try:
            new_statics, new_dynamics = encoder(images)
        finally:
            block.block.conv2.weight.copy_(original)
    assert not torch.allclose(new_statics[3], statics[3])
    assert not torch.allclose(new_dynamics[3], dynamics[3])


@pytest.mark.isa  # convolutions of two batch sizes
def test_identical_paths_shortcut_equals_stacked_pass(encoder):
    # In float64, as above: the shortcut convolves a batch of 2, the stacked pass one of 4.
    features = torch.rand(2, 64, 16, 24, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    block = copy.deepcopy(encoder.layer1[0]).double()
    with torch.no_grad():
        once, once_mask = block(features, identical_paths=True)
        stacked, stacked_mask = block(torch.cat([features, features]), identical_paths=False)
    torch.testing.assert_close(once, stacked, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(once_mask, stacked_mask, rtol=1e-10, atol=1e-12)


def test_asa_block_rejects_odd_stack_and_wrong_block():
    block = networks.ASABlock(networks.BasicBlock(8, 8))
    with pytest.raises(ValueError, match="even size"):
        block(torch.rand(3, 8, 4, 4))
    with pytest.raises(TypeError, match="block must be a BasicBlock or Bottleneck"):
        networks.ASABlock(torch.nn.Conv2d(8, 8, 3))


def test_stem_matches_the_resnet_encoders(encoder):
    # Both encoders build their stem from the same helper: same names, same output for same weights.
    resnet = networks.ResNetEncoder(18, num_input_images=2).eval()
    stem_names = [name for name in encoder.state_dict() if name.startswith(("conv1.", "bn1."))]
    assert stem_names == [name for name in resnet.state_dict() if name.startswith(("conv1.", "bn1."))]
    resnet.load_state_dict({name: encoder.state_dict()[name] for name in stem_names}, strict=False)
    images = torch.rand(2, 6, HEIGHT, WIDTH, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        static, dynamic = encoder(images)
        expected = resnet(images)[0]
    torch.testing.assert_close(static[0], expected, rtol=0, atol=0)
    torch.testing.assert_close(dynamic[0], expected, rtol=0, atol=0)
