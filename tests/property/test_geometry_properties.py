"""Properties of asanet.geometry over random rotations, poses, point sets and trajectories.

Claimed: the torch and Eigen paths of so3_exp / pose_vector_to_matrix / invert_pose agree and
give rotations (orthonormal, det +1) for angles up to 1e3 rad, exactly the identity at 0 and
finite gradients there; so3_log inverts so3_exp below pi; quaternions round-trip; Umeyama
recovers a similarity from non-degenerate points and refuses degenerate ones naming them;
odometry errors vanish for an estimate that is a similarity of the ground truth; trajectory
files round-trip, and a damaged line is refused naming the file and the line.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import assume, given
from hypothesis import strategies as st

from asanet import geometry
from property_strategies import DTYPES, SEEDS, assert_refused, rotation_matrix

ANGLES = st.one_of(st.floats(0, 1e-6), st.floats(1e-6, 1e-2), st.floats(1e-2, math.pi), st.floats(math.pi, 1e3),
                   st.sampled_from([0.0, 1e-3, math.pi - 1e-9, math.pi, 2 * math.pi]))


@st.composite
def axis_angles(draw, count: int = 4):
    """``(count, 3)`` float64 rotation vectors with angles from 0 to 1e3 rad (near 0 and pi included)."""
    generator = np.random.default_rng(draw(SEEDS))
    axes = generator.normal(size=(count, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([draw(ANGLES) for _ in range(count)])
    return axes * angles[:, None]


@given(axis_angles(), DTYPES)
def test_so3_exp_gives_rotations_and_its_two_paths_agree(vectors, dtype):
    eigen = geometry.so3_exp(vectors)
    torch_path = geometry.so3_exp(torch.from_numpy(vectors).to(dtype))
    independent = rotation_matrix(torch.from_numpy(vectors)).numpy()
    tolerance = 1e-9 if dtype == torch.float64 else 1e-5
    angles = np.linalg.norm(vectors, axis=1)
    # The float32 tensor holds the angle to a relative 6e-8: that much rotation, times the angle.
    torch_tolerance = tolerance * np.maximum(1.0, angles)[:, None, None]
    np.testing.assert_allclose(eigen, independent, atol=1e-9 * max(1.0, float(angles.max())))
    assert (np.abs(torch_path.double().numpy() - independent) <= torch_tolerance).all()
    for rotation in (eigen, torch_path.double().numpy()):
        np.testing.assert_allclose(rotation @ np.swapaxes(rotation, 1, 2), np.broadcast_to(np.eye(3), rotation.shape),
                                   atol=tolerance)
        np.testing.assert_allclose(np.linalg.det(rotation), 1.0, atol=tolerance)
    zero_rows = (vectors == 0).all(axis=1)
    assert (eigen[zero_rows] == np.eye(3)).all()


@given(DTYPES, st.floats(0, 1e-3))
def test_so3_exp_gradient_is_finite_at_and_near_zero(dtype, angle):
    vector = torch.tensor([angle, -0.5 * angle, 0.25 * angle], dtype=dtype, requires_grad=True)
    (gradient,) = torch.autograd.grad(geometry.so3_exp(vector).sum(), vector)
    assert bool(torch.isfinite(gradient).all())


@given(axis_angles())
def test_so3_log_inverts_so3_exp_below_pi(vectors):
    angles = np.linalg.norm(vectors, axis=1)
    assume((angles < math.pi - 1e-6).all())
    np.testing.assert_allclose(geometry.so3_log(geometry.so3_exp(vectors)), vectors, atol=1e-9)


@given(axis_angles(), SEEDS, DTYPES)
def test_pose_vectors_and_inverse_poses_agree_between_torch_and_eigen(vectors, seed, dtype):
    translation = np.random.default_rng(seed).normal(scale=10.0, size=vectors.shape)
    pose_vectors = np.concatenate([vectors, translation], axis=1)
    eigen = geometry.pose_vector_to_matrix(pose_vectors)
    torch_path = geometry.pose_vector_to_matrix(torch.from_numpy(pose_vectors).to(dtype)).double().numpy()
    scale = max(1.0, float(np.abs(pose_vectors).max()))
    tolerance = (1e-9 if dtype == torch.float64 else 1e-5) * scale
    np.testing.assert_allclose(torch_path, eigen, atol=tolerance)
    np.testing.assert_array_equal(eigen[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (len(eigen), 4)))
    inverse = geometry.invert_pose(eigen)
    identity = np.broadcast_to(np.eye(4), eigen.shape)
    np.testing.assert_allclose(inverse @ eigen, identity, atol=1e-9 * scale)
    torch_inverse = geometry.invert_pose(torch.from_numpy(eigen).to(dtype)).double().numpy()
    np.testing.assert_allclose(torch_inverse, inverse, atol=tolerance * scale)
    angles = np.linalg.norm(vectors, axis=1)
    if (angles < math.pi - 1e-6).all():
        np.testing.assert_allclose(geometry.matrix_to_pose_vector(eigen), pose_vectors, atol=1e-9 * scale)


@given(st.lists(st.floats(-10, 10), min_size=4, max_size=4))
def test_quaternions_round_trip_up_to_sign(values):
    quaternion = np.array(values)
    assume(np.linalg.norm(quaternion) > 1e-3)
    rotation = geometry.quaternion_to_rotation(quaternion)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    back = geometry.rotation_to_quaternion(rotation)
    unit = quaternion / np.linalg.norm(quaternion)
    unit = unit if unit[3] >= 0 else -unit
    assert back[3] >= 0
    np.testing.assert_allclose(np.abs(back), np.abs(unit), atol=1e-9)
    np.testing.assert_allclose(geometry.quaternion_to_rotation(back), rotation, atol=1e-9)


@st.composite
def similarities(draw):
    generator = np.random.default_rng(draw(SEEDS))
    scale = draw(st.floats(1e-2, 1e2))
    rotation = geometry.so3_exp(generator.normal(size=3) * draw(st.floats(0, math.pi)))
    translation = generator.normal(scale=draw(st.floats(0, 1e3)), size=3)
    return scale, rotation, translation


@given(st.integers(3, 30), SEEDS, similarities(), st.booleans())
def test_umeyama_recovers_a_similarity_from_non_degenerate_points(count, seed, similarity, with_scale):
    scale, rotation, translation = similarity
    scale = scale if with_scale else 1.0
    source = np.random.default_rng(seed).normal(scale=5.0, size=(count, 3))
    centred = source - source.mean(0)
    singular = np.linalg.svd(centred, compute_uv=False)
    assume(singular[1] > 1e-2 * singular[0])  # not (nearly) collinear: the rotation is determined
    target = scale * source @ rotation.T + translation
    found = geometry.umeyama(source, target, with_scale=with_scale)
    np.testing.assert_allclose(found.scale, scale, rtol=1e-8)
    np.testing.assert_allclose(found.rotation, rotation, atol=1e-7)
    np.testing.assert_allclose(found.translation, translation, atol=1e-7 * max(1.0, float(np.abs(translation).max())))


@given(st.sampled_from(["coincident", "collinear", "too_few", "nan", "inf", "count_mismatch", "shape"]),
       st.sampled_from(["source", "target"]), SEEDS)
def test_umeyama_refuses_degenerate_points_naming_them(degeneracy, name, seed):
    generator = np.random.default_rng(seed)
    points = {"source": generator.normal(size=(6, 3)), "target": generator.normal(size=(6, 3))}
    bad = points[name]
    if degeneracy == "coincident":
        bad[:] = bad[0]
    elif degeneracy == "collinear":
        bad[:] = np.outer(generator.normal(size=6), generator.normal(size=3)) + generator.normal(size=3)
    elif degeneracy == "too_few":
        points = {key: value[:2] for key, value in points.items()}
    elif degeneracy == "nan":
        bad[generator.integers(6), generator.integers(3)] = math.nan
    elif degeneracy == "inf":
        bad[generator.integers(6), generator.integers(3)] = -math.inf
    elif degeneracy == "count_mismatch":
        points[name] = bad[:4]
    else:
        points[name] = bad[:, :2]
    names = [name, "points"] if degeneracy in ("too_few",) else [name]
    assert_refused(geometry.umeyama, points["source"], points["target"], names=names)


@st.composite
def trajectories(draw, min_frames=3, max_frames=40):
    """A random walk of camera-to-world poses (turning, so its positions are not collinear)."""
    frames = draw(st.integers(min_frames, max_frames))
    generator = np.random.default_rng(draw(SEEDS))
    steps = np.concatenate([generator.normal(scale=0.1, size=(frames - 1, 3)),
                            generator.normal(scale=2.0, size=(frames - 1, 3)) + [0, 0, 3]], axis=1)
    relative = geometry.pose_vector_to_matrix(steps)
    return geometry.chain_relative_poses(relative)


@given(trajectories(), similarities(), st.sampled_from(["7dof", "6dof", "scale", "none"]))
def test_odometry_errors_vanish_for_a_similarity_of_the_ground_truth(gt, similarity, align):
    scale, rotation, translation = similarity
    if align == "none":
        est = gt
    else:
        # A transform of the world that the alignment can undo (6dof: rigid; scale: scale only).
        scale = 1.0 if align == "6dof" else scale
        rotation, translation = (np.eye(3), np.zeros(3)) if align == "scale" else (rotation, translation)
        est = geometry.apply_sim3(gt, 1.0 / scale, rotation, translation)
    positions = gt[:, :3, 3] - gt[:, :3, 3].mean(0)
    singular = np.linalg.svd(positions, compute_uv=False)
    assume(singular[1] > 1e-3 * singular[0])
    metrics = geometry.odometry_metrics(gt, est, align=align, lengths=[2, 5, 10], step=1)
    extent = max(1.0, float(np.abs(gt[:, :3, 3]).max()))
    # Rotation angles come from acos(clamp((trace - 1) / 2)), which resolves only sqrt(2 eps) rad (1e-6 deg) near 0.
    assert metrics["ate"] <= 1e-6 * extent and metrics["rpe_trans"] <= 1e-6 * extent and metrics["rpe_rot"] <= 1e-5
    for key in ("t_err", "r_err"):
        assert math.isnan(metrics[key]) == (metrics["segments"] == 0)
        assert metrics["segments"] == 0 or abs(metrics[key]) <= 1e-4


@given(trajectories(min_frames=2, max_frames=12), st.sampled_from(["kitti", "tum"]), st.data())
def test_trajectory_files_round_trip_and_a_damaged_line_names_file_and_line(tmp_path_factory, poses, format, data):
    folder = tmp_path_factory.mktemp("trajectory")
    path = folder / f"poses.{format}.txt"
    timestamps = np.arange(len(poses)) * 0.1 + 1e9 if format == "tum" else None
    geometry.write_trajectory(path, poses, format, timestamps=timestamps)
    read = geometry.read_trajectory(path, format)
    np.testing.assert_allclose(read.poses, poses, atol=1e-6 * max(1.0, float(np.abs(poses).max())))
    lines = path.read_text().splitlines()
    line = data.draw(st.sampled_from([index for index, text in enumerate(lines) if not text.startswith("#")]))
    damage = data.draw(st.sampled_from(["drop_number", "extra_number", "word", "nan"]))
    fields = lines[line].split()
    if damage == "drop_number":
        fields = fields[:-1]
    elif damage == "extra_number":
        fields = fields + ["1.0"]
    elif damage == "word":
        fields[data.draw(st.integers(0, len(fields) - 1))] = "pose"
    else:
        fields[data.draw(st.integers(1, len(fields) - 1))] = "nan"
    lines[line] = " ".join(fields)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError) as caught:
        geometry.read_trajectory(path, format)
    assert f"{path}:{line + 1}:" in str(caught.value)
