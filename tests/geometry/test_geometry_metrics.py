"""Odometry metrics (docs/evaluation.md) against the numpy implementation, on real and random trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asanet import geometry
from asanet.geometry.reference import odometry_metrics as numpy_metrics
from geometry_test_data import (
    TRAJECTORIES,
    kitti_poses,
    perturb,
    random_drive,
    random_rotations,
    requires_trajectories,
    sim3,
)

SCALAR_KEYS = ("t_err", "r_err", "ate", "rpe_trans", "rpe_rot", "scale")


def assert_metrics_agree(metrics: dict, expected: dict, rtol: float = 1e-9) -> None:
    for key in SCALAR_KEYS:
        assert metrics[key] == pytest.approx(expected[key], rel=rtol, abs=1e-15, nan_ok=True), key
    assert metrics["segments"] == expected["segments"]
    assert list(metrics["per_length"]) == list(expected["per_length"])
    for length, errors in expected["per_length"].items():
        for key in ("t_err", "r_err"):
            assert metrics["per_length"][length][key] == pytest.approx(errors[key], rel=rtol), (length, key)
        assert metrics["per_length"][length]["segments"] == errors["segments"]


@requires_trajectories
@pytest.mark.parametrize("estimate", ["ORB", "SPTAM"])
@pytest.mark.parametrize("align", ["none", "scale", "6dof", "7dof"])
def test_kitti_00_metrics_match_numpy(estimate, align):
    gt, est = kitti_poses("gt"), kitti_poses(estimate)
    metrics = geometry.odometry_metrics(gt, est, align=align)
    assert_metrics_agree(metrics, numpy_metrics(gt, est, align))
    assert metrics["frames"] == 4541 and metrics["align"] == align
    # 454 segment starts x 8 lengths, minus those running past the end of the 3.7 km drive.
    assert 3000 < metrics["segments"] < 454 * 8


@requires_trajectories
def test_kitti_00_orb_slam2_devkit_numbers():
    # ORB-SLAM2 (stereo) on sequence 00 as its paper reports from the devkit: 0.70 %, 0.25 deg/100 m.
    metrics = geometry.odometry_metrics(kitti_poses("gt"), kitti_poses("ORB")[:, :3], align="none")
    assert metrics["t_err"] == pytest.approx(0.70, abs=0.01)
    assert metrics["r_err"] == pytest.approx(0.25, abs=0.01)
    assert metrics["scale"] == 1.0


@requires_trajectories
def test_ground_truth_under_a_known_sim3_has_zero_error_after_7dof():
    gt = kitti_poses("gt")
    rotation = geometry.so3_exp([-0.4, 0.9, 0.2])
    distorted = sim3(0.05, rotation, np.array([10.0, 20.0, -5.0]), gt)
    metrics = geometry.odometry_metrics(gt, distorted, align="7dof")
    assert metrics["scale"] == pytest.approx(20.0, rel=1e-9)
    assert metrics["ate"] < 1e-9 and metrics["t_err"] < 1e-9
    # Rotation errors are acos of a trace at 1 - 1e-16: the acos floor of double precision.
    assert metrics["r_err"] < 1e-4
    # Without the scale, the same estimate is far off.
    assert geometry.odometry_metrics(gt, distorted, align="6dof")["t_err"] > 50.0


def test_random_drives_match_numpy():
    rng = np.random.default_rng(5)
    gt = random_drive(rng, 700)
    estimate = perturb(rng, gt, rotation_noise=2e-3, translation_noise=0.02)
    estimate = sim3(0.3, random_rotations(rng, 1)[0], rng.normal(size=3), estimate)
    for align in ("none", "scale", "6dof", "7dof"):
        assert_metrics_agree(geometry.odometry_metrics(gt, estimate, align=align), numpy_metrics(gt, estimate, align))
    lengths, step = (50, 125.5), 3
    metrics = geometry.odometry_metrics(gt, estimate, lengths=lengths, step=step)
    assert_metrics_agree(metrics, numpy_metrics(gt, estimate, "7dof", lengths, step))
    assert list(metrics["per_length"]) == [50, 125.5]


def test_devkit_segment_end_is_the_first_frame_beyond_the_length():
    # A straight drive of 1 m per frame: a 100 m segment from frame 0 ends at frame 101
    # (distance 101 > 100), not 100; an estimate with the last step 2 m long shows it.
    gt = np.tile(np.eye(4), (120, 1, 1))
    gt[:, 2, 3] = np.arange(120.0)
    est = gt.copy()
    est[101:, 2, 3] += 1.0  # the step 100 -> 101 is 2 m
    metrics = geometry.odometry_metrics(gt, est, align="none", lengths=[100], step=200)
    assert metrics["segments"] == 1
    assert metrics["t_err"] == pytest.approx(1.0, rel=1e-12)  # 1 m over 100 m
    assert metrics["rpe_trans"] == pytest.approx(1.0 / 119, rel=1e-12)


def test_short_trajectory_has_no_segments():
    rng = np.random.default_rng(3)
    gt = random_drive(rng, 30, step_metres=0.1)
    metrics = geometry.odometry_metrics(gt, perturb(rng, gt, 1e-3, 1e-3))
    assert metrics["segments"] == 0 and metrics["per_length"] == {}
    assert math.isnan(metrics["t_err"]) and math.isnan(metrics["r_err"])
    assert metrics["ate"] > 0


@requires_trajectories
def test_tum_fr1_xyz_monocular_estimate_needs_sim3_after_association():
    gt = geometry.read_trajectory(TRAJECTORIES / "freiburg1_xyz-groundtruth.txt", "tum")
    est = geometry.read_trajectory(TRAJECTORIES / "freiburg1_xyz-ORB_kf_mono.txt", "tum")
    gt_matched, est_matched = geometry.associate_trajectories(gt, est, max_difference=0.01)
    assert len(est_matched.poses) == len(est.poses) == 32
    assert np.abs(gt_matched.timestamps - est_matched.timestamps).max() <= 0.01
    with pytest.raises(ValueError, match="same number of poses"):
        geometry.odometry_metrics(gt.poses, est.poses)
    ate = {align: geometry.odometry_metrics(gt_matched.poses, est_matched.poses, align=align)["ate"]
           for align in ("6dof", "7dof")}
    metrics = geometry.odometry_metrics(gt_matched.poses, est_matched.poses, align="7dof")
    assert metrics["segments"] == 0  # a desk-sized motion has no 100 m segment
    # Segments of a size that fits the motion, to compare the segment errors too.
    short = dict(lengths=(0.25, 0.5, 1.0), step=1)
    assert_metrics_agree(
        geometry.odometry_metrics(gt_matched.poses, est_matched.poses, align="7dof", **short),
        numpy_metrics(gt_matched.poses, est_matched.poses, "7dof", **short),
    )
    assert ate["7dof"] < 0.5 * ate["6dof"]
    assert abs(metrics["scale"] - 1.0) > 0.05
    assert ate["7dof"] < 0.015  # metres, on a ~1 m by 0.5 m handheld motion


def bad(poses: np.ndarray, index: int, value) -> np.ndarray:
    poses = poses.copy()
    poses[index] = value
    return poses



def drive() -> np.ndarray:
    return random_drive(np.random.default_rng(0), 20)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: (drive()[:2], drive()[:2]), "at least 3 poses"),
        (lambda: (drive(), drive()[:19]), "same number of poses"),
        (lambda: (bad(drive(), 4, np.nan), drive()), "gt pose 4 is not finite"),
        (lambda: (drive(), drive()[:, :3] + np.where(np.arange(20)[:, None, None] == 5, [[0, 0, 0, np.inf]], 0)),
         "est pose 5 is not finite"),
        (lambda: (drive(), bad(drive(), 7, np.diag([1.0, 1.0, 1.1, 1.0]))),
         "est pose 7 has a rotation block that is not a rotation"),
        (lambda: (drive(), bad(drive(), 2, np.diag([1.0, 1.0, -1.0, 1.0]))), "est pose 2 has a rotation block"),
        (lambda: (drive(), bad(drive(), 3, np.full((4, 4), 0.0))), "est pose 3 has bottom row"),
        (lambda: (drive(), np.tile(np.eye(4), (20, 1, 1))), "est positions points are coincident"),
        (lambda: (drive(), drive()[:, :3, :3]), r"est must have shape \(\*, 4, 4\) or \(\*, 3, 4\)"),
    ],
)
def test_bad_trajectories_raise_value_error(make, message):
    gt, est = make()
    with pytest.raises(ValueError, match=message):
        geometry.odometry_metrics(gt, est)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="align must be one of"):
        geometry.odometry_metrics(drive(), drive(), align="sim3")
    with pytest.raises(ValueError, match="lengths must be positive"):
        geometry.odometry_metrics(drive(), drive(), lengths=[100, -1])
    with pytest.raises(ValueError, match="step must be at least 1"):
        geometry.odometry_metrics(drive(), drive(), step=0)
    with pytest.raises(TypeError, match="step must be an int"):
        geometry.odometry_metrics(drive(), drive(), step=2.5)


def test_collinear_trajectory_cannot_be_aligned_in_6dof_but_scale_works():
    straight = np.tile(np.eye(4), (30, 1, 1))
    straight[:, 2, 3] = np.arange(30.0)
    with pytest.raises(ValueError, match="collinear"):
        geometry.odometry_metrics(straight, straight, align="6dof")
    metrics = geometry.odometry_metrics(straight, sim3(2.0, np.eye(3), np.zeros(3), straight), align="scale")
    assert metrics["scale"] == pytest.approx(0.5, rel=1e-12) and metrics["ate"] < 1e-12


def test_torch_trajectories_give_the_numpy_result():
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(8)
    gt = random_drive(rng, 250)
    est = perturb(rng, gt, 1e-3, 0.01)
    from_numpy = geometry.odometry_metrics(gt, est, lengths=(50, 100))
    from_torch = geometry.odometry_metrics(torch.from_numpy(gt), torch.from_numpy(est[:, :3]), lengths=(50, 100))
    assert from_torch == from_numpy
