"""PackedEgoMotionPath: the inference VO path gives the training MotionNet's ego-motion."""

import copy

import pytest
import torch
import torch.nn.functional as F

import asanet.networks as networks
from asanet.networks.packed import onednn_usable
from network_testing import HEIGHT, WIDTH, randomise_batch_norm


def trained_like(motion_net, seed=3):
    """A copy with non-trivial BatchNorm statistics, so that the folding is exercised."""
    model = copy.deepcopy(motion_net)
    randomise_batch_norm(model, seed=seed)
    return model.eval()


@pytest.mark.parametrize("num_layers", [18, 50])
def test_pose_equals_full_motion_net_in_float64(num_layers, image_pair):
    torch.manual_seed(num_layers)
    motion_net = trained_like(networks.MotionNet(num_layers)).double()
    target, source = (x.double() for x in image_pair)
    with torch.no_grad():
        want_T, want_pose, _ = motion_net(target, source)
        got_T, got_pose = networks.PackedEgoMotionPath(motion_net)(target, source)
    torch.testing.assert_close(got_pose, want_pose, rtol=1e-12, atol=1e-15)
    torch.testing.assert_close(got_T, want_T, rtol=1e-12, atol=1e-15)


def test_pose_equals_full_motion_net_in_float32_with_onednn(motion_net, image_pair):
    model = trained_like(motion_net)
    assert onednn_usable(image_pair[0]), "this CPU build of torch has oneDNN: the prepacked path must run here"
    with torch.inference_mode():
        want_T, want_pose, _ = model(*image_pair)
        got_T, got_pose = networks.PackedEgoMotionPath(model)(*image_pair)
    assert got_pose.dtype == torch.float32
    torch.testing.assert_close(got_pose, want_pose, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(got_T, want_T, rtol=1e-4, atol=1e-6)


# Entering torch.backends.mkldnn.flags also sets oneDNN's TF32 flag, which warns on builds without Intel GPUs.
@pytest.mark.filterwarnings("ignore:TF32 acceleration on top of oneDNN")
def test_onednn_and_fallback_agree_and_other_batches_repack(motion_net, image_pair):
    path = networks.PackedEgoMotionPath(trained_like(motion_net))
    with torch.no_grad():
        packed = path(*image_pair)[1]
        single = path(image_pair[0][:1], image_pair[1][:1])[1]  # another batch: another packed weight
        with torch.backends.mkldnn.flags(enabled=False):
            fallback = path(*image_pair)[1]
    torch.testing.assert_close(packed, fallback, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(single, packed[:1], rtol=1e-4, atol=1e-6)


ACTIVATIONS = {"none": lambda y: y, "relu": F.relu, "sigmoid": torch.sigmoid}


def conv_and_batch_norm(dtype):
    torch.manual_seed(5)
    conv, batch_norm = torch.nn.Conv2d(8, 16, 3, 2, 1, bias=False), torch.nn.BatchNorm2d(16)
    randomise_batch_norm(batch_norm, seed=6)
    return conv.to(dtype), batch_norm.to(dtype).eval()


@pytest.mark.parametrize("activation", ["none", "relu", "sigmoid"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_folded_convolution_matches_conv_then_batch_norm(activation, dtype):
    conv, batch_norm = conv_and_batch_norm(dtype)
    folded = networks.FoldedConvolution(conv, batch_norm, activation)
    x = torch.randn(3, 8, 10, 14, dtype=dtype).contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        want = ACTIVATIONS[activation](batch_norm(conv(x)))
        got = folded(x)
    tolerance = {"rtol": 1e-4, "atol": 1e-5} if dtype == torch.float32 else {"rtol": 1e-12, "atol": 1e-13}
    torch.testing.assert_close(got, want, **tolerance)


def test_folded_convolution_packs_again_after_a_cast():
    conv, batch_norm = conv_and_batch_norm(torch.float32)
    folded = networks.FoldedConvolution(conv, batch_norm, "relu")
    x = torch.randn(2, 8, 10, 14)
    with torch.no_grad():
        first = folded(x)
        folded.weight.mul_(2.0)  # a later cast must not reuse the weight packed before it
        folded.double().float()
        again = folded(x)
        want = F.relu(F.conv2d(x, folded.weight, folded.bias, 2, 1))
    torch.testing.assert_close(again, want, rtol=1e-4, atol=1e-5)
    assert not torch.allclose(again, first)


@pytest.mark.parametrize("identical_paths", [True, False])
def test_packed_block_static_output_is_the_block_static_output(identical_paths):
    torch.manual_seed(7)
    block = networks.ASABlock(networks.BasicBlock(8, 16, stride=2)).double()
    randomise_batch_norm(block, seed=8)
    block.eval()
    paths = torch.randn(2 if identical_paths else 4, 8, 12, 16, dtype=torch.float64)
    packed = networks.PackedASABlock(block)
    with torch.no_grad():
        want = block(paths, identical_paths=identical_paths)[0]
        both = packed(paths, identical_paths=identical_paths)
        static = packed(paths, identical_paths=identical_paths, static_only=True)
    batch = want.shape[0] // 2
    torch.testing.assert_close(both, want, rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(static, want[:batch], rtol=1e-12, atol=1e-14)


def test_a_training_motion_net_stays_in_training_mode(motion_net, image_pair):
    model = trained_like(motion_net).train()
    path = networks.PackedEgoMotionPath(model)
    assert all(module.training for module in model.modules())
    with torch.no_grad():
        want = model.eval().ego_motion(*image_pair)[1]
        got = path(*image_pair)[1]
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)


def test_bad_inputs_are_named():
    with pytest.raises(TypeError, match="motion_net must be a MotionNet, got PoseNet"):
        networks.PackedEgoMotionPath(networks.PoseNet(18))
    with pytest.raises(ValueError, match="activation must be one of"):
        networks.FoldedConvolution(torch.nn.Conv2d(1, 1, 1), activation="elu")
    with pytest.raises(ValueError, match="conv must use numeric zero padding"):
        networks.FoldedConvolution(torch.nn.Conv2d(1, 1, 3, padding=1, padding_mode="reflect"))


def test_bad_images_are_named(motion_net):
    path = networks.PackedEgoMotionPath(motion_net)
    with pytest.raises(ValueError, match="target and source must have the same shape"):
        path(torch.rand(1, 3, HEIGHT, WIDTH), torch.rand(1, 3, HEIGHT, WIDTH + 32))
