"""SE(3)/Sim(3) basics of asanet.geometry against independent numpy float64 implementations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asanet import geometry
from asanet.geometry.reference import quaternion_to_rotation, skew, so3_exp_series
from geometry_test_data import kitti_poses, random_rotations, requires_trajectories


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def random_axis_angles(rng: np.random.Generator, count: int) -> np.ndarray:
    """Angles spread over [0, pi), including tiny and near-pi ones."""
    axes = rng.normal(size=(count, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([
        rng.uniform(0, np.pi, count - 8),
        [0.0, 1e-12, 1e-8, 1e-4, 9.99e-4, 1.001e-3, np.pi - 1e-6, np.pi - 1e-9],
    ])
    return axes * angles[:, None]


def test_so3_exp_matches_the_matrix_exponential_series(rng):
    axis_angles = random_axis_angles(rng, 200)
    np.testing.assert_allclose(geometry.so3_exp(axis_angles), so3_exp_series(axis_angles), rtol=0, atol=1e-14)


def test_so3_exp_single_vector_and_known_value():
    rotation = geometry.so3_exp([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_so3_log_inverts_exp_over_the_whole_range(rng):
    axis_angles = random_axis_angles(rng, 200)
    recovered = geometry.so3_log(so3_exp_series(axis_angles))
    np.testing.assert_allclose(recovered, axis_angles, rtol=0, atol=1e-10)
    # Near 0 the relative accuracy matters: the small vectors come back to full precision.
    tiny = np.array([[1e-12, -2e-12, 3e-12], [1e-8, 0, 0]])
    np.testing.assert_allclose(geometry.so3_log(so3_exp_series(tiny)), tiny, rtol=1e-6, atol=0)


def test_so3_log_near_pi_and_at_pi():
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    for angle in (np.pi - 1e-7, np.pi):
        rotation = so3_exp_series((axis * angle)[None])[0]
        recovered = geometry.so3_log(rotation)
        assert abs(np.linalg.norm(recovered) - angle) < 1e-9
        # At exactly pi, -axis is as good as axis: compare the rotations.
        np.testing.assert_allclose(so3_exp_series(recovered[None])[0], rotation, atol=1e-12)


def test_pose_vector_round_trip_and_layout(rng):
    vectors = np.concatenate([random_axis_angles(rng, 50), rng.normal(size=(50, 3))], axis=1)
    matrices = geometry.pose_vector_to_matrix(vectors)
    assert matrices.shape == (50, 4, 4)
    np.testing.assert_allclose(matrices[:, :3, :3], so3_exp_series(vectors[:, :3]), atol=1e-14)
    np.testing.assert_array_equal(matrices[:, :3, 3], vectors[:, 3:])
    np.testing.assert_array_equal(matrices[:, 3], np.tile([0, 0, 0, 1.0], (50, 1)))
    np.testing.assert_allclose(geometry.matrix_to_pose_vector(matrices), vectors, atol=1e-10)
    np.testing.assert_allclose(geometry.matrix_to_pose_vector(matrices[:, :3]), vectors, atol=1e-10)


def test_invert_compose_for_se3_and_sim3(rng):
    rotations = random_rotations(rng, 20)
    poses = np.tile(np.eye(4), (20, 1, 1))
    poses[:, :3, :3] = rotations * rng.uniform(0.5, 2.0, size=(20, 1, 1))  # Sim(3) blocks
    poses[:, :3, 3] = rng.normal(size=(20, 3))
    np.testing.assert_allclose(geometry.invert_pose(poses), np.linalg.inv(poses), atol=1e-13)
    others = np.linalg.inv(poses[::-1])
    np.testing.assert_allclose(geometry.compose_poses(poses, others), poses @ others, atol=1e-13)
    np.testing.assert_allclose(geometry.compose_poses(poses[0], others), poses[0] @ others, atol=1e-13)
    assert geometry.compose_poses(poses[0], poses[1]).shape == (4, 4)


def test_sim3_matrix_matches_apply_sim3(rng):
    rotation = random_rotations(rng, 1)[0]
    matrix = geometry.sim3_matrix(2.5, rotation, [1.0, -2.0, 3.0])
    np.testing.assert_allclose(matrix[:3, :3], 2.5 * rotation)
    poses = geometry.pose_vector_to_matrix(rng.normal(size=(5, 6)))
    moved = geometry.apply_sim3(poses, 2.5, rotation, [1.0, -2.0, 3.0])
    # Camera centres move like points; orientations rotate; the poses stay rigid.
    np.testing.assert_allclose(moved[:, :3, 3], (matrix[:3, :3] @ poses[:, :3, 3].T).T + [1.0, -2.0, 3.0], atol=1e-13)
    np.testing.assert_allclose(moved[:, :3, :3], rotation @ poses[:, :3, :3], atol=1e-13)


@requires_trajectories
def test_relative_poses_and_chaining_round_trip_on_kitti_00():
    w_T_c = kitti_poses("gt")
    next_T_current = geometry.relative_poses(w_T_c)
    assert next_T_current.shape == (len(w_T_c) - 1, 4, 4)
    np.testing.assert_allclose(next_T_current, np.linalg.inv(w_T_c[1:]) @ w_T_c[:-1], atol=1e-12)
    chained = geometry.chain_relative_poses(next_T_current, w_T_c0=w_T_c[0])
    # 4540 chained motions: the error stays at the level of rounding per step, metres over 3.7 km.
    np.testing.assert_allclose(chained, w_T_c, atol=1e-8)


def test_chaining_follows_spec_convention():
    # Each motion c(i+1)_T_ci moves points 1 m towards the camera: the camera drives forward.
    motions = geometry.pose_vector_to_matrix(np.tile([0, 0, 0, 0, 0, -1.0], (3, 1)))
    chained = geometry.chain_relative_poses(motions)
    np.testing.assert_allclose(chained[:, 2, 3], [0, 1, 2, 3])
    assert geometry.chain_relative_poses(np.zeros((0, 4, 4))).shape == (1, 4, 4)


def test_quaternions_match_the_textbook_formula(rng):
    quaternions = rng.normal(size=(100, 4)) * rng.uniform(0.5, 2, size=(100, 1))
    rotations = geometry.quaternion_to_rotation(quaternions)
    np.testing.assert_allclose(rotations, quaternion_to_rotation(quaternions), atol=1e-14)
    back = geometry.rotation_to_quaternion(rotations)
    assert (back[:, 3] >= 0).all()
    unit = quaternions / np.linalg.norm(quaternions, axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs((back * unit).sum(axis=1)), 1.0, atol=1e-12)


def test_torch_tensors_in_and_out():
    vectors = torch.tensor([[0.1, -0.2, 0.3, 1.0, 2.0, 3.0]], dtype=torch.float32)
    matrices = geometry.pose_vector_to_matrix(vectors)
    assert isinstance(matrices, torch.Tensor) and matrices.dtype == torch.float32
    expected = geometry.pose_vector_to_matrix(vectors.double().numpy())
    np.testing.assert_allclose(matrices.numpy(), expected, atol=1e-6)
    np.testing.assert_allclose(geometry.matrix_to_pose_vector(matrices).numpy(), vectors.numpy(), atol=1e-6)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: geometry.so3_exp(np.zeros((4, 2))),
         r"axis_angle must have shape \(3,\) or \(\*, 3\) \(axis-angle vectors\), got shape \(4, 2\)"),
        (lambda: geometry.so3_exp([np.nan, 0, 0]), "axis_angle entry 0 is not finite"),
        (lambda: geometry.so3_log(np.diag([1.0, 1.0, -1.0])), "rotation entry 0 is not a rotation"),
        (lambda: geometry.so3_log(2 * np.eye(3)), "not a rotation"),
        (lambda: geometry.matrix_to_pose_vector(np.diag([1.0, 2.0, 1.0, 1.0])),
         "rotation block that is not a rotation"),
        (lambda: geometry.invert_pose(np.zeros((4, 4))), "bottom row"),
        (lambda: geometry.invert_pose(np.eye(4)[:3] * 0), "singular"),
        (lambda: geometry.compose_poses(np.tile(np.eye(4), (2, 1, 1)), np.tile(np.eye(4), (3, 1, 1))),
         "same number of poses"),
        (lambda: geometry.relative_poses(np.eye(4)[None]), "at least 2 poses"),
        (lambda: geometry.quaternion_to_rotation([0.0, 0.0, 0.0, 0.0]), "non-zero quaternion"),
        (lambda: geometry.pose_vector_to_matrix([1, 2, 3]),
         r"pose_vector must have shape \(6,\) or \(\*, 6\) \(rx, ry, rz, tx, ty, tz\), got shape \(3,\)$"),
        (lambda: geometry.quaternion_to_rotation([1.0, 0.0]),
         r"quaternion must have shape \(4,\) or \(\*, 4\) \(qx, qy, qz, qw\), got shape \(2,\)$"),
        (lambda: geometry.invert_pose(np.eye(3)),
         r"a_T_b must have shape \(4, 4\) or \(3, 4\) or \(\*, 4, 4\) or \(\*, 3, 4\)"),
    ],
)
def test_bad_input_raises_value_error(call, message):
    with pytest.raises(ValueError, match=message):
        call()


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda pose: geometry.compose_poses(np.eye(4), pose), "b_T_c"),
        (lambda pose: geometry.matrix_to_pose_vector(pose), "a_T_b"),
        (lambda pose: geometry.so3_log(pose[:3, :3]), "rotation"),
    ],
)
def test_tensor_requiring_grad_raises_type_error_on_the_eigen_path(call, name):
    # The Eigen computation would cut the graph; refusing beats returning a grad-less tensor.
    pose = geometry.pose_vector_to_matrix(torch.tensor([0.1, -0.2, 0.3, 1.0, 2.0, 3.0], requires_grad=True))
    message = rf"{name} requires grad.*not differentiable.*pose_vector_to_matrix and invert_pose"
    with pytest.raises(TypeError, match=message):
        call(pose)
    call(pose.detach())  # accepted without grad


def test_non_numeric_input_raises_type_error():
    with pytest.raises(TypeError, match="axis_angle must be an array of real numbers"):
        geometry.so3_exp(["a", "b", "c"])


def test_skew_helper_is_the_cross_product():
    # Guards the reference itself: [a]x b = a x b.
    a, b = np.array([[1.0, 2.0, 3.0]]), np.array([-1.0, 0.5, 2.0])
    np.testing.assert_allclose(skew(a)[0] @ b, np.cross(a[0], b))
