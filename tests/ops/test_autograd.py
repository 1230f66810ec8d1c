"""The ops' autograd (csrc/ops/autograd.cpp) asks each backward op for exactly the gradients
autograd needs, and passes the gradients of unused outputs as empty tensors (zeros), not as
zero-filled ones. Observed with a TorchDispatchMode, which sees the backward ops' calls below
autograd with their arguments."""

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from asanet import ops


class BackwardCalls(TorchDispatchMode):
    """Records (op name, arguments) of every asanet backward op called inside the mode."""

    def __init__(self):
        super().__init__()
        self.calls = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = func.name()
        if name.startswith("asanet::") and name.endswith("_backward"):
            self.calls.append((name, args))
        return func(*args, **(kwargs or {}))


def backward_calls(loss: torch.Tensor) -> list:
    with BackwardCalls() as mode:
        loss.backward()
    return mode.calls


def camera(batch=2, height=6, width=8):
    K = torch.tensor([[0.6 * width, 0, width / 2], [0, 1.9 * height, height / 2], [0, 0, 1]])
    pose = torch.eye(4)[:3].expand(batch, 3, 4).clone()
    pose[:, :, 3] = torch.tensor([0.05, 0.0, 0.1])
    return K, pose


def test_warp_asks_only_for_the_parts_that_need_a_gradient_and_passes_unused_outputs_empty():
    image, source_depth = torch.rand(2, 3, 6, 8), torch.rand(2, 1, 6, 8) + 1
    depth = (torch.rand(2, 1, 6, 8) + 1).requires_grad_()
    K, pose = camera()
    pose.requires_grad_()
    source_depth.requires_grad_()
    (warped_image, warped_depth), coords, z, valid = ops.inverse_warp((image, source_depth), depth, K, pose)
    calls = backward_calls(warped_depth.sum() + z.sum())  # warped_image and coords unused
    assert [name for name, _ in calls] == ["asanet::_inverse_warp_backward"]
    grad_warped, grad_coords, grad_z, *_, output_mask = calls[0][1]
    assert list(output_mask) == [False, True, True, True]  # image, source depth, depth, pose
    assert grad_warped[0].numel() == 0 and grad_warped[1].shape == warped_depth.shape
    assert grad_coords.numel() == 0 and grad_z.shape == z.shape
    assert image.grad is None and source_depth.grad is not None and depth.grad is not None
    assert pose.grad is not None and not valid.requires_grad


def test_warp_without_a_pose_gradient_does_not_ask_for_one():
    src = torch.rand(2, 4, 6, 8, requires_grad=True)
    depth = torch.rand(2, 1, 6, 8) + 1
    K, pose = camera()
    calls = backward_calls(ops.inverse_warp(src, depth, K, pose).warped.sum())
    assert list(calls[0][1][-1]) == [True, False, False]
    assert src.grad is not None


def test_pair_ops_ask_only_for_the_input_that_needs_a_gradient():
    pred, target = torch.rand(2, 3, 6, 8, requires_grad=True), torch.rand(2, 3, 6, 8)
    z, interpolated = torch.rand(2, 1, 6, 8) + 1, (torch.rand(2, 1, 6, 8) + 1).requires_grad_()
    residual, pose = torch.zeros(2, 6, 6, 8), camera()[1].requires_grad_()
    cases = [
        ("asanet::_photometric_error_backward", ops.photometric_error(pred, target).sum(), [True, False]),
        ("asanet::_ssim_backward", ops.ssim(target, pred).sum(), [False, True]),
        ("asanet::_geometric_error_backward", ops.geometric_error(z, interpolated).sum(), [False, True]),
        ("asanet::_motion_field_pose_backward", ops.motion_field_pose(residual, pose).sum(), [False, True]),
    ]
    for name, loss, expected in cases:
        calls = backward_calls(loss)
        assert [call[0] for call in calls] == [name]
        assert list(calls[0][1][-1]) == expected, name


def test_auto_select_asks_only_for_given_inputs_that_need_a_gradient():
    pe_rigid = torch.rand(2, 2, 6, 8, requires_grad=True)
    pe_identity = torch.rand(2, 2, 6, 8, requires_grad=True)  # data: never gets a gradient
    ge_rigid = torch.rand(2, 2, 6, 8)
    selection = ops.auto_select(pe_rigid, pe_identity, ge_rigid=ge_rigid)
    calls = backward_calls(selection.pe.mean())  # ge unused
    name, (grad_pe, grad_ge, _route, sources, output_mask) = calls[0]
    assert name == "asanet::_auto_select_backward" and sources == 2
    assert list(output_mask) == [True, False, False, False]  # pe_rigid, pe_dynamic, ge_rigid, ge_dynamic
    assert grad_ge.numel() == 0 and grad_pe.shape == (2, 1, 6, 8)
    assert pe_rigid.grad is not None and pe_identity.grad is None


def test_no_gradient_no_backward_node():
    pred = torch.rand(2, 3, 6, 8, requires_grad=True)
    with torch.no_grad():
        error = ops.photometric_error(pred, torch.rand(2, 3, 6, 8))
    assert error.grad_fn is None and not error.requires_grad
