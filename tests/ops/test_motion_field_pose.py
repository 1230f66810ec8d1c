"""asanet.ops.motion_field_pose: the per-pixel poses of the motion field (docs/operators.md,
motion_field_pose): against an independent formula, float32 accuracy, determinism, bad input.

The kernel against the reference on the sample inputs (values, gradients, gradcheck, opcheck,
compile): test_op_samples.py."""

import pytest
import torch

from asanet import ops
from asanet.ops import reference
from op_testing import (
    assert_all_bitwise_equal,
    motion_field_inputs,
    results_for_thread_counts,
    rotation_from_axis_angle,
)


def test_each_pixel_is_the_matrix_exponential_of_its_residual_composed_with_the_ego_motion():
    residual, pose = motion_field_inputs(torch.float64, (2, 6, 3, 11), 0.4, seed=3)
    per_pixel = ops.motion_field_pose(residual, pose)
    assert per_pixel.shape == (2, 3, 11, 3, 4)
    vectors = residual.permute(0, 2, 3, 1)  # (B, H, W, 6)
    delta = torch.cat([rotation_from_axis_angle(vectors[..., :3]), vectors[..., 3:, None]], -1)  # matrix_exp
    bottom = torch.tensor([0.0, 0, 0, 1], dtype=torch.float64).expand(2, 3, 11, 1, 4)
    ego = torch.cat([pose, torch.tensor([0.0, 0, 0, 1], dtype=torch.float64).expand(2, 1, 4)], 1)
    expected = torch.cat([delta, bottom], -2) @ ego[:, None, None]
    torch.testing.assert_close(per_pixel, expected[..., :3, :], rtol=0, atol=1e-12)


def test_a_zero_residual_gives_the_ego_motion_bitwise():
    _, pose = motion_field_inputs(torch.float32, (3, 6, 4, 21), 0.1, homogeneous=True, seed=4)
    per_pixel = ops.motion_field_pose(torch.zeros(3, 6, 4, 21), pose)
    assert torch.equal(per_pixel, pose[:, None, None, :3].expand(3, 4, 21, 3, 4))


@pytest.mark.reference
@pytest.mark.parametrize("rotation_scale", [3e-4, 1e-3, 1e-2, 0.3])
def test_float32_gradients_are_accurate_near_the_taylor_threshold(rotation_scale):
    """Against float64: the half-angle form of (1 - cos θ) / θ² keeps float32 gradients within 1e-6
    where a direct float32 evaluation (the reference's) loses up to ~1e-4 (near θ = 1e-3)."""
    residual, pose = motion_field_inputs(torch.float64, (2, 6, 6, 37), rotation_scale, seed=5)
    weight = torch.randn(2, 6, 37, 3, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(6))

    def gradients(dtype):
        leaves = [residual.to(dtype).clone().requires_grad_(), pose.to(dtype).clone().requires_grad_()]
        (ops.motion_field_pose(*leaves) * weight.to(dtype)).sum().backward()
        return [leaf.grad.double() for leaf in leaves]

    truth = gradients(torch.float64)
    for got, want in zip(gradients(torch.float32), truth):
        scale = max(1.0, float(want.abs().max()))
        torch.testing.assert_close(got, want, rtol=0, atol=2e-6 * scale)


def test_deterministic_across_runs_and_thread_counts():
    residual, pose = motion_field_inputs(torch.float32, (3, 6, 40, 160), 0.05, seed=7)
    weight = torch.randn(3, 40, 160, 3, 4, generator=torch.Generator().manual_seed(8))

    def compute():
        leaves = [residual.clone().requires_grad_(), pose.clone().requires_grad_()]
        per_pixel = ops.motion_field_pose(*leaves)
        return [per_pixel.detach(), *torch.autograd.grad((per_pixel * weight).sum(), leaves)]

    assert_all_bitwise_equal(results_for_thread_counts(compute))


def test_opcheck_backward_for_every_output_mask():
    residual, pose = motion_field_inputs(torch.float64, (2, 6, 3, 10), 0.2, seed=9)
    grad = torch.randn(2, 3, 10, 3, 4, dtype=torch.float64)
    for output_mask in ([True, True], [True, False], [False, True], [False, False]):
        torch.library.opcheck(torch.ops.asanet._motion_field_pose_backward.default, (grad, residual, pose, output_mask))


def test_one_gradient_alone_is_bitwise_the_one_computed_with_the_other():
    residual, pose = motion_field_inputs(torch.float32, (2, 6, 5, 17), 0.2, seed=10)
    grad = torch.randn(2, 5, 17, 3, 4)
    both = torch.ops.asanet._motion_field_pose_backward(grad, residual, pose, [True, True])
    assert torch.equal(torch.ops.asanet._motion_field_pose_backward(grad, residual, pose, [True, False])[0], both[0])
    assert torch.equal(torch.ops.asanet._motion_field_pose_backward(grad, residual, pose, [False, True])[1], both[1])


@pytest.mark.reference
def test_non_finite_residuals_propagate_to_their_own_pixel_only():
    residual, pose = motion_field_inputs(torch.float32, (1, 6, 2, 9), 0.1, seed=11)
    residual[0, 1, 1, 4] = float("nan")
    per_pixel = ops.motion_field_pose(residual, pose)
    bad = torch.isnan(per_pixel).flatten(3).any(-1)
    assert bool(bad[0, 1, 4]) and int(bad.sum()) == 1
    # Against the float64 evaluation (op_testing.assert_close): 1e-6 is 8 ulps of the poses' entries.
    exact = reference.motion_field_pose(residual.double(), pose.double())
    torch.testing.assert_close(per_pixel[~bad].double(), exact[~bad], rtol=0, atol=1e-6)


@pytest.mark.parametrize(
    "residual, pose, error, match",
    [
        (torch.zeros(1, 6, 4), torch.eye(4)[None], ValueError, "residual must have 4 dimensions"),
        (torch.zeros(1, 3, 4, 5), torch.eye(4)[None], ValueError, r"residual must have shape \(\*, 6, \*, \*\)"),
        (torch.zeros(1, 6, 0, 5), torch.eye(4)[None], ValueError, "residual must not be empty"),
        (torch.zeros(2, 6, 4, 5), torch.eye(4)[None], ValueError, r"src_T_tgt must have shape \(2, 4, 4\)"),
        (torch.zeros(1, 6, 4, 5), torch.eye(4), ValueError, "src_T_tgt must have 3 dimensions"),
        (torch.zeros(1, 6, 4, 5), torch.eye(4)[None, :2], ValueError, r"src_T_tgt must have shape \(1, 3, 4\)"),
        (torch.zeros(1, 6, 4, 5, dtype=torch.int64), torch.eye(4)[None], TypeError, "residual must be float32"),
        (torch.zeros(1, 6, 4, 5), torch.eye(4, dtype=torch.float64)[None], TypeError, "src_T_tgt has dtype"),
        (torch.zeros(1, 6, 4, 5), torch.eye(4, device="meta")[None], ValueError, "src_T_tgt is on meta"),
        (torch.zeros(1, 6, 4, 5).numpy(), torch.eye(4)[None], TypeError, "residual must be a torch.Tensor"),
    ],
)
def test_bad_input_raises(residual, pose, error, match):
    with pytest.raises(error, match=f"asanet.motion_field_pose: {match}"):
        ops.motion_field_pose(residual, pose)
