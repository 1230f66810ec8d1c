"""Umeyama alignment (6-DoF, 7-DoF, scale-only) against numpy, on random and real data."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asanet import geometry
from asanet.geometry.reference import scale_only
from asanet.geometry.reference import umeyama as numpy_umeyama
from geometry_test_data import kitti_poses, random_rotations, requires_trajectories


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(77)


@pytest.mark.parametrize("with_scale", [True, False])
def test_umeyama_matches_numpy_on_noisy_random_points(rng, with_scale):
    source = rng.normal(size=(50, 3)) * [3.0, 1.0, 0.5]
    rotation = random_rotations(rng, 1)[0]
    target = 1.7 * source @ rotation.T + [0.5, -1.0, 2.0] + rng.normal(scale=0.05, size=(50, 3))
    scale, R, t = geometry.umeyama(source, target, with_scale=with_scale)
    expected_scale, expected_R, expected_t = numpy_umeyama(source, target, with_scale)
    assert scale == pytest.approx(expected_scale, rel=1e-12)
    np.testing.assert_allclose(R, expected_R, atol=1e-12)
    np.testing.assert_allclose(t, expected_t, atol=1e-11)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    if not with_scale:
        assert scale == 1.0


def test_umeyama_recovers_a_reflection_free_rotation_for_planar_points(rng):
    source = np.concatenate([rng.normal(size=(30, 2)), np.zeros((30, 1))], axis=1)
    rotation = random_rotations(rng, 1)[0]
    scale, R, t = geometry.umeyama(source, source @ rotation.T)
    np.testing.assert_allclose(R, rotation, atol=1e-12)
    assert scale == pytest.approx(1.0, rel=1e-12)


@requires_trajectories
def test_known_sim3_on_kitti_00_ground_truth_is_recovered_to_1e9():
    positions = kitti_poses("gt")[:, :3, 3]
    rotation = geometry.so3_exp([0.3, -1.2, 2.0])
    scale_true, translation_true = 0.37, np.array([120.0, -45.5, 3.25])
    target = scale_true * positions @ rotation.T + translation_true
    scale, R, t = geometry.umeyama(positions, target)
    assert abs(scale - scale_true) <= 1e-9 * scale_true
    np.testing.assert_allclose(R, rotation, rtol=0, atol=1e-9)
    np.testing.assert_allclose(t, translation_true, rtol=1e-9, atol=1e-9)
    # The 6-DoF fit of a purely rigid copy is recovered too.
    _, R6, t6 = geometry.umeyama(positions, positions @ rotation.T + translation_true, with_scale=False)
    np.testing.assert_allclose(R6, rotation, atol=1e-9)
    np.testing.assert_allclose(t6, translation_true, rtol=1e-9, atol=1e-9)


@requires_trajectories
def test_sim3_alignment_of_real_estimate_matches_numpy():
    gt = kitti_poses("gt")[:, :3, 3]
    est = kitti_poses("ORB")[:, :3, 3]
    scale, R, t = geometry.umeyama(est, gt)
    expected = numpy_umeyama(est, gt)
    assert scale == pytest.approx(expected[0], rel=1e-12)
    np.testing.assert_allclose(R, expected[1], atol=1e-12)
    np.testing.assert_allclose(t, expected[2], atol=1e-10)


def test_scale_only_alignment(rng):
    source = rng.normal(size=(40, 3))
    target = 2.5 * source + rng.normal(scale=0.01, size=(40, 3))
    assert geometry.align_scale(source, target) == pytest.approx(scale_only(source, target), rel=1e-14)
    assert geometry.align_scale(source, 3.0 * source) == pytest.approx(3.0, rel=1e-15)


def test_torch_points_are_accepted(rng):
    source = rng.normal(size=(10, 3))
    scale, R, t = geometry.umeyama(torch.from_numpy(source).float(), torch.from_numpy(2 * source).float())
    assert isinstance(R, np.ndarray) and scale == pytest.approx(2.0, rel=1e-6)


def test_align_trajectories_reexpresses_and_aligns(rng):
    poses = geometry.pose_vector_to_matrix(rng.normal(size=(30, 6)))
    rotation = random_rotations(rng, 1)[0]
    moved = geometry.apply_sim3(poses, 4.0, rotation, [1.0, 2.0, 3.0])
    aligned = geometry.align_trajectories(poses, moved, "7dof")
    np.testing.assert_allclose(aligned.gt[0], np.eye(4), atol=1e-13)
    np.testing.assert_allclose(aligned.est, aligned.gt, atol=1e-11)
    assert aligned.alignment.scale == pytest.approx(0.25, rel=1e-12)


@pytest.mark.parametrize(
    "source, target, message",
    [
        (np.zeros((2, 3)), np.zeros((2, 3)), "at least 3 points"),
        (np.ones((5, 3)), np.random.default_rng(0).normal(size=(5, 3)), "source points are coincident"),
        (np.outer(np.arange(6.0), [1.0, 2.0, 3.0]), np.random.default_rng(0).normal(size=(6, 3)),
         "source points are collinear"),
        (np.random.default_rng(0).normal(size=(6, 3)), np.outer(np.arange(6.0), [1.0, 0.0, 0.0]) + 5,
         "target points are collinear"),
        (np.array([[np.nan, 0, 0], [1, 0, 0], [0, 1, 0]]), np.eye(3), "source point 0 is not finite"),
        (np.eye(3), np.array([[0, 0, 0], [1, 0, np.inf], [0, 1, 0]]), "target point 1 is not finite"),
        (np.zeros((4, 3)), np.zeros((5, 3)), "same number of points"),
        (np.zeros((4, 2)), np.zeros((4, 2)), r"source must have shape \(\*, 3\)"),
    ],
)
def test_degenerate_point_sets_raise_value_error(source, target, message):
    with pytest.raises(ValueError, match=message):
        geometry.umeyama(source, target)


def test_collinear_points_with_rounding_noise_are_still_collinear():
    direction = np.array([0.3, -0.5, 0.8])
    line = np.outer(np.linspace(0, 100, 50), direction) @ geometry.so3_exp([0.1, 0.2, 0.3]).T
    with pytest.raises(ValueError, match="collinear"):
        geometry.umeyama(line, line + 1.0, with_scale=False)


def test_scale_only_of_points_at_the_origin_raises():
    with pytest.raises(ValueError, match="all at the origin"):
        geometry.align_scale(np.zeros((4, 3)), np.ones((4, 3)))
