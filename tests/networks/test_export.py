"""torch.export of DepthNet and of the VO path; fused inference copies match eval outputs."""

import copy

import pytest
import torch

import asanet.networks as networks
from network_testing import randomise_batch_norm


def test_depth_net_exports_and_matches(depth_net):
    images = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    model = depth_net.eval()
    exported = torch.export.export(model, (images,))
    with torch.no_grad():
        eager = model(images)
        traced = exported.module()(images)
    assert len(traced) == 4
    for got, want in zip(traced, eager):
        torch.testing.assert_close(got, want)


def test_vo_path_exports_and_matches(motion_net):
    generator = torch.Generator().manual_seed(1)
    target, source = torch.rand(1, 3, 32, 64, generator=generator), torch.rand(1, 3, 32, 64, generator=generator)
    vo_path = networks.EgoMotionPath(motion_net.eval())
    exported = torch.export.export(vo_path, (target, source))
    with torch.no_grad():
        eager = vo_path(target, source)
        traced = exported.module()(target, source)
    torch.testing.assert_close(traced[0], eager[0])
    torch.testing.assert_close(traced[1], eager[1])


def test_fused_inference_copies_match_eval_outputs(motion_net, depth_net):
    # In float64, where folding the BatchNorms into the convolutions is exact up to 1e-16: in
    # float32 the folded weights round differently and channels-last convolutions sum in another
    # order (oneDNN's algorithm depends on the layout and the CPU's ISA).
    generator = torch.Generator().manual_seed(2)
    target, source = (torch.rand(1, 3, 64, 64, generator=generator, dtype=torch.float64) for _ in range(2))
    motion = copy.deepcopy(motion_net).double()
    randomise_batch_norm(motion, seed=3)
    motion.eval()
    fused = networks.fuse_for_inference(motion)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in motion.modules())  # original untouched
    channels_last = [x.contiguous(memory_format=torch.channels_last) for x in (target, source)]
    with torch.no_grad():
        expected = motion(target, source)
        got = fused(*channels_last)
        vo = fused.ego_motion(*channels_last)
    torch.testing.assert_close(got[0], expected[0], rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(vo[1], expected[1], rtol=1e-10, atol=1e-12)
    unfused = copy.deepcopy(depth_net).double().eval()
    depth = networks.fuse_for_inference(unfused, channels_last=False)
    with torch.no_grad():
        for got_disp, want_disp in zip(depth(target), unfused(target)):
            torch.testing.assert_close(got_disp, want_disp, rtol=1e-10, atol=1e-12)


# Importing Inductor touches torch.jit internals that warn about their own deprecation.
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.isa  # Inductor's vector code follows the CPU
def test_compile_for_inference_matches_eager():
    torch.manual_seed(4)
    block = networks.ASABlock(networks.BasicBlock(8, 16, stride=2))
    randomise_batch_norm(block, seed=5)
    block.eval()
    compiled = networks.compile_for_inference(block)
    paths = torch.rand(2, 8, 8, 8).contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        got_features, got_attention = compiled(paths)
        want_features, want_attention = block(paths)
    torch.testing.assert_close(got_features, want_features, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(got_attention, want_attention, rtol=1e-4, atol=1e-5)
