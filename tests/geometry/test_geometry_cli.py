"""``asanet eval-odometry`` run in-process through asanet.cli.main."""

from __future__ import annotations

import json

import numpy as np
import pytest

from asanet import cli, geometry
from geometry_test_data import TRAJECTORIES, kitti_poses, requires_trajectories


@requires_trajectories
def test_eval_odometry_kitti_prints_and_writes_json_and_plot(tmp_path, capsys):
    cv2 = pytest.importorskip("cv2")
    json_path, plot_path = tmp_path / "metrics.json", tmp_path / "top.png"
    code = cli.main([
        "eval-odometry", str(TRAJECTORIES / "KITTI_00_gt.txt"), str(TRAJECTORIES / "KITTI_00_ORB.txt"),
        "--align", "7dof", "--json", str(json_path), "--plot", str(plot_path),
    ])
    assert code == 0
    printed = capsys.readouterr().out
    expected = geometry.odometry_metrics(kitti_poses("gt"), kitti_poses("ORB"), align="7dof")
    assert f"{expected['t_err']:.3f} %" in printed and f"{expected['r_err']:.3f} deg/100m" in printed
    data = json.loads(json_path.read_text())
    for key in ("t_err", "r_err", "ate", "rpe_trans", "rpe_rot", "scale"):
        assert data[key] == pytest.approx(expected[key], rel=1e-12)
    assert data["per_length"]["800"]["segments"] == expected["per_length"][800]["segments"]
    assert data["format"] == "kitti" and data["align"] == "7dof"
    image = cv2.imread(str(plot_path))
    assert image is not None and image.shape == (800, 800, 3)
    assert (image < 128).any(axis=2).mean() > 0.005  # the curves are drawn
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "top.png"]


@requires_trajectories
def test_eval_odometry_tum_associates_and_writes_null_for_missing_segments(tmp_path, capsys):
    json_path = tmp_path / "tum.json"
    code = cli.main([
        "eval-odometry", str(TRAJECTORIES / "freiburg1_xyz-groundtruth.txt"),
        str(TRAJECTORIES / "freiburg1_xyz-ORB_kf_mono.txt"), "--json", str(json_path),
    ])
    assert code == 0
    data = json.loads(json_path.read_text())
    assert data["format"] == "tum" and data["frames"] == 32
    assert data["t_err"] is None and data["segments"] == 0  # JSON has no NaN
    assert 0 < data["ate"] < 0.015 and data["scale"] > 1.05
    assert "n/a" in capsys.readouterr().out


def test_eval_odometry_reports_malformed_file_with_line(tmp_path, capsys):
    good = tmp_path / "gt.txt"
    geometry.write_trajectory(good, np.tile(np.eye(4), (5, 1, 1)), "kitti")
    broken = tmp_path / "est.txt"
    broken.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 oops\n")
    assert cli.main(["eval-odometry", str(good), str(broken), "--format", "kitti"]) == 1
    assert "est.txt:2: 'oops' is not a number" in capsys.readouterr().err


def test_eval_odometry_rejects_mixed_formats(tmp_path, capsys):
    kitti, tum = tmp_path / "a.txt", tmp_path / "b.txt"
    geometry.write_trajectory(kitti, np.tile(np.eye(4), (3, 1, 1)), "kitti")
    geometry.write_trajectory(tum, np.tile(np.eye(4), (3, 1, 1)), "tum", timestamps=np.arange(3.0))
    assert cli.main(["eval-odometry", str(kitti), str(tum)]) == 1
    assert "is a kitti file but" in capsys.readouterr().err
