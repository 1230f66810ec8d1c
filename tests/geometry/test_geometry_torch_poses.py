"""The torch path of asanet.geometry.so3_exp, pose_vector_to_matrix and invert_pose: the same maps
as the Eigen path, differentiable, in the input's dtype and on its device."""

import math

import numpy as np
import pytest
import torch

from asanet import geometry
from asanet.geometry._torch_poses import skew


def matrix_exp_rotation(axis_angle: torch.Tensor) -> torch.Tensor:
    return torch.linalg.matrix_exp(skew(axis_angle))


@pytest.mark.parametrize("scale", [1e-9, 1e-4, 1e-2, 0.5, 3.0])
def test_rotation_matches_matrix_exponential(scale):
    axis_angle = scale * torch.randn(16, 3, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    rotation = geometry.so3_exp(axis_angle)
    torch.testing.assert_close(rotation, matrix_exp_rotation(axis_angle), atol=1e-12, rtol=0)
    identity = torch.eye(3, dtype=torch.float64).expand(16, 3, 3)
    torch.testing.assert_close(rotation @ rotation.transpose(-1, -2), identity, atol=1e-12, rtol=0)


def test_quarter_turn_about_z():
    rotation = geometry.so3_exp(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    expected = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    torch.testing.assert_close(rotation, expected, atol=1e-15, rtol=0)


def test_pose_matrix_layout_and_zero_rotation_is_exact():
    pose_vector = torch.tensor([[0.0, 0.0, 0.0, 1.5, -2.0, 3.0], [0.1, -0.2, 0.3, 0.0, 0.0, 0.0]])
    matrix = geometry.pose_vector_to_matrix(pose_vector)
    assert matrix.shape == (2, 4, 4) and matrix.dtype == torch.float32
    assert torch.equal(matrix[0, :3, :3], torch.eye(3))
    assert torch.equal(matrix[0, :3, 3], pose_vector[0, 3:])
    assert torch.equal(matrix[:, 3], torch.tensor([[0.0, 0.0, 0.0, 1.0]] * 2))
    torch.testing.assert_close(matrix[1, :3, :3], matrix_exp_rotation(pose_vector[1, :3]))


def test_any_leading_dimensions():
    pose_vector = 0.1 * torch.randn(2, 3, 5, 6, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    matrix = geometry.pose_vector_to_matrix(pose_vector)
    assert matrix.shape == (2, 3, 5, 4, 4)
    torch.testing.assert_close(matrix.reshape(-1, 4, 4), geometry.pose_vector_to_matrix(pose_vector.reshape(-1, 6)))


@pytest.mark.parametrize("scale", [0.0, 1e-5, 0.7])
def test_gradient_is_finite_and_correct_near_zero(scale):
    generator = torch.Generator().manual_seed(4)
    pose_vector = (scale * torch.randn(3, 6, generator=generator, dtype=torch.float64)).requires_grad_()
    assert torch.autograd.gradcheck(geometry.pose_vector_to_matrix, (pose_vector,))


def test_torch_and_eigen_paths_agree():
    rng = np.random.default_rng(7)
    vectors = np.concatenate([rng.normal(scale=1.0, size=(40, 3)), rng.normal(size=(40, 3))], axis=1)
    vectors[:4, :3] *= 1e-6  # the Taylor branches
    eigen = geometry.pose_vector_to_matrix(vectors)
    tensor = geometry.pose_vector_to_matrix(torch.from_numpy(vectors).requires_grad_())
    assert tensor.requires_grad and tensor.dtype == torch.float64
    np.testing.assert_allclose(tensor.detach().numpy(), eigen, rtol=0, atol=1e-14)
    np.testing.assert_allclose(geometry.so3_exp(torch.from_numpy(vectors[:, :3])).numpy(), eigen[:, :3, :3], atol=1e-14)
    inverse = geometry.invert_pose(torch.from_numpy(eigen))
    np.testing.assert_allclose(inverse.numpy(), geometry.invert_pose(eigen), rtol=0, atol=1e-13)
    np.testing.assert_allclose(geometry.invert_pose(torch.from_numpy(eigen[:, :3])).numpy(), inverse.numpy(), atol=0)


def test_invert_pose_is_differentiable_and_inverts():
    generator = torch.Generator().manual_seed(6)
    a_T_b = geometry.pose_vector_to_matrix(0.3 * torch.randn(4, 6, generator=generator, dtype=torch.float64))
    b_T_a = geometry.invert_pose(a_T_b)
    torch.testing.assert_close(b_T_a @ a_T_b, torch.eye(4, dtype=torch.float64).expand(4, 4, 4), atol=1e-14, rtol=0)
    pose_vector = 0.3 * torch.randn(2, 6, generator=generator, dtype=torch.float64)
    assert torch.autograd.gradcheck(
        lambda vector: geometry.invert_pose(geometry.pose_vector_to_matrix(vector)), (pose_vector.requires_grad_(),)
    )
    assert torch.autograd.gradcheck(geometry.invert_pose, (a_T_b[:, :3].clone().requires_grad_(),))


def test_dtype_and_device_are_kept():
    vector = torch.tensor([[0.1, -0.2, 0.3, 1.0, 2.0, 3.0]], device="meta")
    assert geometry.pose_vector_to_matrix(vector).device.type == "meta"
    assert geometry.invert_pose(torch.eye(4, dtype=torch.float64)[None]).dtype == torch.float64
    assert geometry.so3_exp(torch.zeros(3, dtype=torch.int64)).dtype == torch.float64  # integers: float64


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match=r"pose_vector must have shape \(\.\.\., 6\)"):
        geometry.pose_vector_to_matrix(torch.zeros(2, 7))
    with pytest.raises(ValueError, match=r"axis_angle must have shape \(\.\.\., 3\)"):
        geometry.so3_exp(torch.zeros(2, 4))
    with pytest.raises(ValueError, match=r"a_T_b must have shape \(\.\.\., 4, 4\) or \(\.\.\., 3, 4\)"):
        geometry.invert_pose(torch.zeros(3, 3))
