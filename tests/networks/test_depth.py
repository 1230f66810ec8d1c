"""ResNet encoders, DepthNet and disp_to_depth: sizes, counts, ranges, checkpoints, bad input."""

import pytest
import torch

import asanet.networks as networks
from network_testing import HEIGHT, WIDTH

TORCHVISION_FC_PARAMETERS = {18: 512 * 1000 + 1000, 50: 2048 * 1000 + 1000}


def count_parameters(module: torch.nn.Module) -> int:
    return sum(parameter.numel() for parameter in module.parameters())


def test_depth_net_resnet18_parameter_counts(depth_net):
    assert count_parameters(depth_net) == 14_329_236
    assert count_parameters(depth_net.encoder) == 11_176_512
    assert count_parameters(depth_net.decoder) == 3_152_724
    # The paper's 14.84 M counts torchvision's unused fc layer as well.
    assert count_parameters(depth_net) + TORCHVISION_FC_PARAMETERS[18] == 14_842_236


def test_depth_net_resnet50_parameter_counts():
    with torch.device("meta"):
        model = networks.DepthNet(50)
    assert count_parameters(model) == 32_522_132
    assert count_parameters(model) + TORCHVISION_FC_PARAMETERS[50] == 34_571_132
    assert model.encoder.num_channels == (64, 256, 512, 1024, 2048)


def test_encoder_feature_shapes():
    encoder = networks.ResNetEncoder(18, num_input_images=2)
    features = encoder(torch.rand(1, 6, HEIGHT, WIDTH))
    assert [tuple(f.shape) for f in features] == [
        (1, channels, HEIGHT // 2 ** (k + 1), WIDTH // 2 ** (k + 1))
        for k, channels in enumerate((64, 64, 128, 256, 512))
    ]


def test_depth_net_outputs_every_scale_in_range(depth_net, image_pair):
    disparities = depth_net(image_pair[0])
    assert len(disparities) == 4
    for scale, disparity in enumerate(disparities):
        assert disparity.shape == (2, 1, HEIGHT // 2**scale, WIDTH // 2**scale)
        assert bool(((disparity > 0) & (disparity < 1)).all())
        depth = networks.disp_to_depth(disparity)
        assert bool(((depth >= 0.1) & (depth <= 100.0)).all())
    # The two images of the batch differ, so the network must not collapse them.
    assert not torch.allclose(disparities[0][0], disparities[0][1])


def test_disp_to_depth_formula():
    sigma = torch.tensor([0.0, 1.0, 0.5])
    depth = networks.disp_to_depth(sigma)
    torch.testing.assert_close(depth, torch.tensor([100.0, 0.1, 1.0 / (0.01 + 9.99 * 0.5)]))
    with pytest.raises(ValueError, match="min_depth < max_depth"):
        networks.disp_to_depth(sigma, min_depth=10.0, max_depth=1.0)


def test_normalisation_happens_inside(depth_net):
    encoder = networks.ResNetEncoder(18).eval()
    images = torch.rand(1, 3, 32, 32)
    with torch.no_grad():
        stem = encoder(images)[0]
        expected = encoder.relu(encoder.bn1(encoder.conv1((images - 0.45) / 0.225)))
    torch.testing.assert_close(stem, expected)


def torchvision_layout_state_dict(model: torch.nn.Module, num_layers: int, prefix_map=lambda name: name):
    """A fresh model's ResNet tensors under torchvision's names, plus a random ``fc``."""
    state_dict = {}
    for name, tensor in model.state_dict().items():
        if ".attention." in name:
            continue
        state_dict[prefix_map(name)] = torch.randn_like(tensor) if tensor.is_floating_point() else tensor + 7
    features = 512 if num_layers == 18 else 2048
    state_dict["fc.weight"] = torch.randn(1000, features)
    state_dict["fc.bias"] = torch.randn(1000)
    return state_dict


def test_load_pretrained_round_trips_torchvision_layout(tmp_path):
    encoder = networks.ResNetEncoder(18)
    checkpoint = torchvision_layout_state_dict(encoder, 18)
    assert "layer1.0.conv1.weight" in checkpoint and "layer2.0.downsample.1.running_var" in checkpoint
    path = tmp_path / "resnet18.pth"
    torch.save(checkpoint, path)
    model = networks.DepthNet(18)
    model.load_pretrained(path)
    loaded = model.encoder.state_dict()
    assert set(loaded) == {name for name in checkpoint if not name.startswith("fc.")}
    for name, tensor in loaded.items():
        assert torch.equal(tensor, checkpoint[name]), name


def test_load_pretrained_accepts_checkpoints_without_batch_counters(tmp_path):
    # torchvision's published ImageNet files predate BatchNorm's num_batches_tracked buffers.
    checkpoint = torchvision_layout_state_dict(networks.ResNetEncoder(18), 18)
    checkpoint = {name: t for name, t in checkpoint.items() if not name.endswith("num_batches_tracked")}
    path = tmp_path / "resnet18_published_layout.pth"
    torch.save(checkpoint, path)
    motion_net = networks.MotionNet(18)
    motion_net.load_pretrained(path)
    assert torch.equal(motion_net.encoder.layer2[1].block.conv1.weight, checkpoint["layer2.1.conv1.weight"])
    depth_net = networks.DepthNet(18)
    depth_net.load_pretrained(path)
    assert torch.equal(depth_net.encoder.bn1.running_var, checkpoint["bn1.running_var"])


def test_multi_image_conv1_rule(tmp_path):
    checkpoint = torchvision_layout_state_dict(networks.ResNetEncoder(18), 18)
    path = tmp_path / "resnet18.pth"
    torch.save(checkpoint, path)
    encoder = networks.ResNetEncoder(18, num_input_images=2)
    encoder.load_pretrained(path)
    expected = torch.cat([checkpoint["conv1.weight"]] * 2, dim=1) / 2
    torch.testing.assert_close(encoder.conv1.weight.data, expected, rtol=0, atol=0)
    assert torch.equal(encoder.layer4[1].bn2.running_mean, checkpoint["layer4.1.bn2.running_mean"])


def test_asanet_encoder_loads_torchvision_layout(tmp_path):
    encoder = networks.ASANetEncoder(18, num_input_images=2)
    attention_before = {n: t.clone() for n, t in encoder.state_dict().items() if ".attention." in n}
    checkpoint = torchvision_layout_state_dict(networks.ResNetEncoder(18), 18)
    path = tmp_path / "resnet18.pth"
    torch.save(checkpoint, path)
    encoder.load_pretrained(path)
    state = encoder.state_dict()
    assert torch.equal(state["layer3.0.block.downsample.0.weight"], checkpoint["layer3.0.downsample.0.weight"])
    assert torch.equal(state["conv1.weight"], torch.cat([checkpoint["conv1.weight"]] * 2, 1) / 2)
    for name, tensor in attention_before.items():
        assert torch.equal(state[name], tensor)


def test_load_pretrained_rejects_mismatched_checkpoints(tmp_path):
    checkpoint = torchvision_layout_state_dict(networks.ResNetEncoder(18), 18)
    wrong_depth = tmp_path / "resnet18.pth"
    torch.save(checkpoint, wrong_depth)
    with torch.device("meta"):
        resnet50 = networks.ResNetEncoder(50)
    with pytest.raises(ValueError, match="does not match the encoder: missing"):
        resnet50.load_pretrained(wrong_depth)
    del checkpoint["layer1.0.bn1.weight"]
    partial = tmp_path / "partial.pth"
    torch.save(checkpoint, partial)
    with pytest.raises(ValueError, match=r"missing \['layer1.0.bn1.weight'\]"):
        networks.ResNetEncoder(18).load_pretrained(partial)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        networks.ResNetEncoder(18).load_pretrained(tmp_path / "absent.pth")


@pytest.mark.parametrize(
    "shape, message",
    [
        ((1, 4, 64, 96), "images must have 3 channels"),
        ((1, 3, 60, 96), "multiples of 32"),
        ((1, 3, 64, 100), "multiples of 32"),
        ((3, 64, 96), r"images must have shape \(B, 3, H, W\)"),
        ((1, 3, 32, 96), "at least 64"),
    ],
)
def test_depth_net_bad_input(depth_net, shape, message):
    with pytest.raises(ValueError, match=message):
        depth_net(torch.rand(shape))


def test_bad_construction_arguments():
    with pytest.raises(ValueError, match=r"num_layers must be one of \(18, 50\)"):
        networks.DepthNet(34)
    with pytest.raises(ValueError, match="num_input_images must be a positive int"):
        networks.ResNetEncoder(18, num_input_images=0)
    with pytest.raises(TypeError, match="images must be a floating-point torch.Tensor, got dtype torch.uint8"):
        networks.ResNetEncoder(18)(torch.zeros(1, 3, 32, 32, dtype=torch.uint8))
