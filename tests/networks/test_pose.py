"""Rodrigues 6-vector -> 4x4 and the per-pixel motion-field composition."""

import math

import pytest
import torch

from asanet.networks import axis_angle_to_rotation_matrix, motion_field_src_T_tgt, pose_vector_to_matrix
from asanet.networks.pose import _skew


def matrix_exp_rotation(axis_angle: torch.Tensor) -> torch.Tensor:
    return torch.linalg.matrix_exp(_skew(axis_angle))


@pytest.mark.parametrize("scale", [1e-9, 1e-4, 1e-2, 0.5, 3.0])
def test_rotation_matches_matrix_exponential(scale):
    axis_angle = scale * torch.randn(16, 3, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    rotation = axis_angle_to_rotation_matrix(axis_angle)
    torch.testing.assert_close(rotation, matrix_exp_rotation(axis_angle), atol=1e-12, rtol=0)
    identity = torch.eye(3, dtype=torch.float64).expand(16, 3, 3)
    torch.testing.assert_close(rotation @ rotation.transpose(-1, -2), identity, atol=1e-12, rtol=0)


def test_quarter_turn_about_z():
    rotation = axis_angle_to_rotation_matrix(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    expected = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    torch.testing.assert_close(rotation, expected, atol=1e-15, rtol=0)


def test_pose_matrix_layout_and_zero_rotation_is_exact():
    pose_vector = torch.tensor([[0.0, 0.0, 0.0, 1.5, -2.0, 3.0], [0.1, -0.2, 0.3, 0.0, 0.0, 0.0]])
    matrix = pose_vector_to_matrix(pose_vector)
    assert matrix.shape == (2, 4, 4)
    assert torch.equal(matrix[0, :3, :3], torch.eye(3))
    assert torch.equal(matrix[0, :3, 3], pose_vector[0, 3:])
    assert torch.equal(matrix[:, 3], torch.tensor([[0.0, 0.0, 0.0, 1.0]] * 2))
    torch.testing.assert_close(matrix[1, :3, :3], matrix_exp_rotation(pose_vector[1, :3]))


@pytest.mark.parametrize("scale", [0.0, 1e-5, 0.7])
def test_gradient_is_finite_and_correct_near_zero(scale):
    generator = torch.Generator().manual_seed(4)
    pose_vector = (scale * torch.randn(3, 6, generator=generator, dtype=torch.float64)).requires_grad_()
    assert torch.autograd.gradcheck(pose_vector_to_matrix, (pose_vector,))


def test_zero_residual_gives_ego_motion_at_every_pixel():
    ego = pose_vector_to_matrix(torch.tensor([[0.02, -0.01, 0.03, 0.5, 0.1, 1.2], [0.0, 0.1, 0.0, -0.3, 0.0, 0.4]]))
    per_pixel = motion_field_src_T_tgt(torch.zeros(2, 6, 4, 5), ego, image_size=(8, 10))
    assert per_pixel.shape == (2, 8, 10, 3, 4)
    assert torch.equal(per_pixel, ego[:, None, None, :3, :].expand(2, 8, 10, 3, 4))


def test_residual_composes_on_the_left_of_the_ego_motion():
    generator = torch.Generator().manual_seed(5)
    ego = pose_vector_to_matrix(0.1 * torch.randn(1, 6, generator=generator, dtype=torch.float64))
    residual = 0.1 * torch.randn(1, 6, 2, 3, generator=generator, dtype=torch.float64)
    per_pixel = motion_field_src_T_tgt(residual, ego)
    for v in range(2):
        for u in range(3):
            expected = pose_vector_to_matrix(residual[0, :, v, u]) @ ego[0]
            torch.testing.assert_close(per_pixel[0, v, u], expected[:3])


def test_residual_is_upsampled_bilinearly_to_the_image_size():
    constant = torch.tensor([0.01, 0.02, -0.03, 0.4, 0.5, 0.6]).reshape(1, 6, 1, 1).expand(1, 6, 2, 3)
    ego = torch.eye(4).unsqueeze(0)
    per_pixel = motion_field_src_T_tgt(constant.contiguous(), ego, image_size=(4, 6))
    expected = pose_vector_to_matrix(constant[0, :, 0, 0])[:3]
    torch.testing.assert_close(per_pixel, expected.expand(1, 4, 6, 3, 4))


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match=r"pose_vector must have shape \(\.\.\., 6\)"):
        pose_vector_to_matrix(torch.zeros(2, 7))
    with pytest.raises(TypeError, match="pose_vector must be a floating-point torch.Tensor, got dtype torch.int64"):
        pose_vector_to_matrix(torch.zeros(2, 6, dtype=torch.int64))
    with pytest.raises(TypeError, match="pose_vector must be a floating-point torch.Tensor, got list"):
        pose_vector_to_matrix([0.0] * 6)
    with pytest.raises(TypeError, match="axis_angle must be a floating-point torch.Tensor, got dtype torch.int32"):
        axis_angle_to_rotation_matrix(torch.zeros(3, dtype=torch.int32))
    with pytest.raises(TypeError, match="residual must be a floating-point torch.Tensor, got ndarray"):
        motion_field_src_T_tgt(torch.zeros(1, 6, 2, 2).numpy(), torch.eye(4)[None])
    with pytest.raises(TypeError, match="residual and src_T_tgt must have the same dtype"):
        motion_field_src_T_tgt(torch.zeros(1, 6, 2, 2), torch.eye(4, dtype=torch.float64)[None])
    with pytest.raises(ValueError, match="residual and src_T_tgt must be on the same device"):
        motion_field_src_T_tgt(torch.zeros(1, 6, 2, 2), torch.eye(4, device="meta")[None])
    with pytest.raises(ValueError, match=r"residual must be a \(B, 6, h, w\)"):
        motion_field_src_T_tgt(torch.zeros(1, 3, 2, 2), torch.eye(4)[None])
    with pytest.raises(ValueError, match="src_T_tgt must be a"):
        motion_field_src_T_tgt(torch.zeros(2, 6, 2, 2), torch.eye(4)[None])
    with pytest.raises(ValueError, match="image_size must be a positive"):
        motion_field_src_T_tgt(torch.zeros(1, 6, 2, 2), torch.eye(4)[None], image_size=(0, 4))
