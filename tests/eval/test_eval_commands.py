"""The commands that take a checkpoint, end to end on tiny synthetic data: eval-depth (odometry
layout and KITTI raw), eval-odometry --checkpoint, predict, odometry and export."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import torch

from asanet import cli
from asanet._atomic import write_npz_atomic
from asanet.eval.model import load_model
from asanet.geometry import read_trajectory
from asanet.metrics import DEPTH_METRIC_NAMES


def run(capsys, *arguments):
    """``asanet ARGUMENTS``: (exit status, stdout, stderr)."""
    status = cli.main([str(argument) for argument in arguments])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def assert_one_line_error(status, err, *fragments):
    assert status == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("asanet "), err
    for fragment in fragments:
        assert fragment in lines[0], err


# --- eval-depth ------------------------------------------------------------------------------
def test_eval_depth_on_synthetic_sequences_reports_every_region(checkpoint, command_data, tmp_path, capsys):
    report = tmp_path / "depth.json"
    status, out, _ = run(capsys, "eval-depth", "--checkpoint", checkpoint, "--data", command_data,
                         "--sequences", "02", "--json", report)
    assert status == 0 and "abs_rel" in out
    data = json.loads(report.read_text())
    assert data["layout"] == "odometry" and data["sequences"] == ["02"]
    for region in ("all", "static", "moving"):
        for scaling in ("median_scaled", "unscaled"):
            assert set(data[region][scaling]) == set(DEPTH_METRIC_NAMES)
            assert all(math.isfinite(value) for value in data[region][scaling].values())
    assert data["all"]["images"] == 8 and data["all"]["scale_ratio_median"] > 0
    for name in ("dynamic", "attention"):  # M_dynamic as trained and the ASA attention
        assert set(data[name]) == {"precision", "recall", "iou", "share"}
        assert 0 <= data[name]["share"] <= 1
    assert 0 < data["movers_share"] < 1


def write_kitti_raw(root, size=(96, 40), frames=(1, 3)):
    """One KITTI raw drive with the given frames of image_02 and a split file listing them."""
    rng = np.random.default_rng(0)
    folder = root / "2011_09_26" / "2011_09_26_drive_0001_sync" / "image_02" / "data"
    folder.mkdir(parents=True)
    for frame in frames:
        cv2.imwrite(str(folder / f"{frame:010d}.png"), rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8))
    split = root / "split.txt"
    split.write_text("".join(f"2011_09_26/2011_09_26_drive_0001_sync {frame} l\n" for frame in frames))
    return split


def write_ground_truth(path, split_lines, depths):
    write_npz_atomic(path, split_lines=np.array(split_lines),
                     **{f"depth_{index:05d}": depth for index, depth in enumerate(depths)})


def test_eval_depth_on_kitti_raw_follows_the_eigen_protocol(checkpoint, tmp_path, capsys):
    split = write_kitti_raw(tmp_path)
    gt = np.zeros((40, 96), dtype=np.float32)
    gt[30, 60], gt[25, 20], gt[5, 10] = 12.0, 30.0, 7.0  # the last is outside the Garg crop
    lines = [f"2011_09_26/2011_09_26_drive_0001_sync {frame:010d} l" for frame in (1, 3)]
    write_ground_truth(tmp_path / "gt_depths.npz", lines, [gt, gt])
    report = tmp_path / "eigen.json"
    status, out, _ = run(capsys, "eval-depth", "--checkpoint", checkpoint, "--data", tmp_path, "--split", split,
                         "--json", report, "--quiet")
    assert status == 0, out
    data = json.loads(report.read_text())
    assert data["layout"] == "kitti_raw" and data["all"]["images"] == 2
    assert all(math.isfinite(data["all"]["median_scaled"][name]) for name in DEPTH_METRIC_NAMES)


def test_eval_depth_refuses_ground_truth_of_another_split(checkpoint, tmp_path, capsys):
    split = write_kitti_raw(tmp_path)
    other = [f"2011_09_26/2011_09_26_drive_0001_sync {frame:010d} l" for frame in (1, 4)]
    write_ground_truth(tmp_path / "gt_depths.npz", other, [np.ones((40, 96), np.float32)] * 2)
    status, _, err = run(capsys, "eval-depth", "--checkpoint", checkpoint, "--data", tmp_path, "--split", split)
    assert_one_line_error(status, err, "exported from another split", "entry 2")


def test_eval_depth_without_ground_truth_says_how_to_export_it(checkpoint, tmp_path, capsys):
    split = write_kitti_raw(tmp_path)
    status, _, err = run(capsys, "eval-depth", "--checkpoint", checkpoint, "--data", tmp_path, "--split", split)
    assert_one_line_error(status, err, "gt_depths.npz", "asanet export-gt-depth")


class ConstantDepthModel:
    """A stand-in for InferenceModel predicting 10 m everywhere at the ground truth's own size."""

    size = (96, 40)

    def depth(self, images):
        return torch.full((images.shape[0], 1, 40, 96), 10.0)


def test_kitti_depth_metrics_of_a_known_prediction(tmp_path):
    from asanet.eval.kitti_depth import evaluate_kitti_depth

    split = write_kitti_raw(tmp_path, frames=(1,))
    gt = np.zeros((40, 96), dtype=np.float32)
    gt[30, 60] = 12.0  # inside the Garg crop (rows 16-38, columns 3-92 of 40x96)
    gt[5, 10] = 7.0  # outside it: ignored
    gt[35, 50] = 90.0  # beyond 80 m: ignored
    write_ground_truth(tmp_path / "gt_depths.npz", ["2011_09_26/2011_09_26_drive_0001_sync 0000000001 l"], [gt])
    result = evaluate_kitti_depth(ConstantDepthModel(), tmp_path, split)
    assert result["unscaled"]["abs_rel"] == pytest.approx(2.0 / 12.0, rel=1e-6)
    assert result["median_scaled"]["abs_rel"] == pytest.approx(0.0, abs=1e-6)
    assert result["scale_ratio_median"] == pytest.approx(1.2, rel=1e-6)


# --- eval-odometry ---------------------------------------------------------------------------
def test_eval_odometry_of_a_checkpoint_writes_trajectories_and_metrics(checkpoint, command_data, tmp_path, capsys):
    report, out_folder = tmp_path / "vo.json", tmp_path / "trajectories"
    status, out, _ = run(capsys, "eval-odometry", "--checkpoint", checkpoint, "--data", command_data,
                         "--sequences", "02", "--json", report, "--out", out_folder, "--quiet")
    assert status == 0 and "ATE 5-frame" in out
    metrics = json.loads(report.read_text())["sequences"]["02"]
    assert metrics["frames"] == 10 and metrics["align"] == "7dof"
    assert metrics["ate"] >= 0 and metrics["ate_5frame"] >= 0
    assert read_trajectory(out_folder / "02.txt").poses.shape == (10, 4, 4)
    assert (out_folder / "02.png").is_file()


def test_eval_odometry_needs_files_or_a_checkpoint(capsys):
    status, _, err = run(capsys, "eval-odometry")
    assert_one_line_error(status, err, "GT and EST", "--checkpoint")


def monodepth2_ate(gt_global_poses, pred_poses, track_length=5):
    """Monodepth2's evaluate_pose.py ATE, transcribed (its loop, dump_xyz and compute_ate)."""
    def dump_xyz(transformations):
        xyzs, cam_to_world = [], np.eye(4)
        xyzs.append(cam_to_world[:3, 3])
        for transformation in transformations:
            cam_to_world = np.dot(cam_to_world, transformation)
            xyzs.append(cam_to_world[:3, 3])
        return xyzs

    def compute_ate(gtruth_xyz, pred_xyz_o):
        offset = gtruth_xyz[0] - pred_xyz_o[0]
        pred_xyz = pred_xyz_o + offset[None, :]
        scale = np.sum(gtruth_xyz * pred_xyz) / np.sum(pred_xyz ** 2)
        alignment_error = pred_xyz * scale - gtruth_xyz
        return np.sqrt(np.sum(alignment_error ** 2)) / gtruth_xyz.shape[0]

    gt_local_poses = [np.linalg.inv(np.dot(np.linalg.inv(gt_global_poses[i - 1]), gt_global_poses[i]))
                      for i in range(1, len(gt_global_poses))]
    ates = []
    for i in range(0, gt_global_poses.shape[0] - 1):
        local_xyzs = np.array(dump_xyz(pred_poses[i:i + track_length - 1]))
        gt_local_xyzs = np.array(dump_xyz(gt_local_poses[i:i + track_length - 1]))
        ates.append(compute_ate(gt_local_xyzs, local_xyzs))
    return np.mean(ates), np.std(ates)


def test_snippet_ate_matches_monodepth2_on_random_trajectories():
    from asanet.eval.odometry import snippet_ate
    from asanet.geometry import chain_relative_poses, pose_vector_to_matrix

    rng = np.random.default_rng(7)
    gt = chain_relative_poses(pose_vector_to_matrix(rng.normal(0, [0.02] * 3 + [0.3] * 3, (30, 6))))
    est = pose_vector_to_matrix(rng.normal(0, [0.02] * 3 + [0.3] * 3, (30, 6)))
    assert snippet_ate(gt, est) == pytest.approx(monodepth2_ate(gt, est), rel=1e-12)


# --- predict ---------------------------------------------------------------------------------
def write_video(path, frames=5, size=(70, 30)):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, size)
    assert writer.isOpened()
    rng = np.random.default_rng(2)
    for _ in range(frames):
        writer.write(rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8))
    writer.release()
    return path


def test_predict_writes_depth_at_the_input_resolution(checkpoint, tmp_path, capsys):
    image = tmp_path / "street.png"
    cv2.imwrite(str(image), np.random.default_rng(0).integers(0, 256, (50, 90, 3), dtype=np.uint8))
    out = tmp_path / "depth"
    status, stdout, _ = run(capsys, "predict", "--checkpoint", checkpoint, image, "--out", out, "--quiet")
    assert status == 0 and "1 frame" in stdout
    depth = np.load(out / "street_depth.npy")
    assert depth.shape == (50, 90) and depth.dtype == np.float32 and (depth > 0).all()
    picture = cv2.imread(str(out / "street_depth.png"))
    assert picture.shape == (50, 90, 3)
    # the same image through the library: the file holds the model's depth
    model = load_model(checkpoint)
    expected = model.depth(torch.from_numpy(cv2.imread(str(image))[..., ::-1].copy()).permute(2, 0, 1)[None] / 255.0)
    np.testing.assert_allclose(depth, expected[0, 0].numpy(), rtol=1e-5)

    before = (out / "street_depth.npy").read_bytes()
    status, _, err = run(capsys, "predict", "--checkpoint", checkpoint, image, "--out", out)
    assert_one_line_error(status, err, "street_depth", "--overwrite")
    assert (out / "street_depth.npy").read_bytes() == before


def test_predict_on_a_video_and_a_folder(checkpoint, tmp_path, capsys):
    video = write_video(tmp_path / "clip.avi")
    status, _, _ = run(capsys, "predict", "--checkpoint", checkpoint, video, "--out", tmp_path / "v", "--quiet",
                       "--max-frames", "3")
    assert status == 0
    assert sorted(p.name for p in (tmp_path / "v").glob("*.npy")) == [f"frame_{i:06d}_depth.npy" for i in range(3)]
    assert np.load(tmp_path / "v" / "frame_000000_depth.npy").shape == (30, 70)
    folder = tmp_path / "frames"
    folder.mkdir()
    for name in ("b.jpg", "a.png"):
        cv2.imwrite(str(folder / name), np.zeros((40, 60, 3), np.uint8))
    status, _, _ = run(capsys, "predict", "--checkpoint", checkpoint, folder, "--out", tmp_path / "f", "--quiet")
    assert status == 0 and len(list((tmp_path / "f").glob("*_depth.png"))) == 2


def test_predict_reports_missing_and_empty_inputs(checkpoint, tmp_path, capsys):
    status, _, err = run(capsys, "predict", "--checkpoint", checkpoint, tmp_path / "nothing.png", "--out", tmp_path)
    assert_one_line_error(status, err, "nothing.png")
    (tmp_path / "empty").mkdir()
    status, _, err = run(capsys, "predict", "--checkpoint", checkpoint, tmp_path / "empty", "--out", tmp_path)
    assert_one_line_error(status, err, "holds no images")
    status, _, err = run(capsys, "predict", "--checkpoint", tmp_path / "missing.pt", tmp_path / "empty",
                         "--out", tmp_path)
    assert status == 1


# --- odometry --------------------------------------------------------------------------------
def test_odometry_of_a_folder_announces_its_intrinsics_guess(checkpoint, command_data, tmp_path, capsys):
    frames = command_data / "sequences" / "02" / "image_2"
    status, _, err = run(capsys, "odometry", "--checkpoint", checkpoint, frames, "--out", tmp_path, "--quiet")
    assert status == 0 and "GUESSED" in err
    poses = read_trajectory(tmp_path / "trajectory.txt").poses
    assert poses.shape == (10, 4, 4) and np.allclose(poses[0], np.eye(4))
    info = json.loads((tmp_path / "odometry.json").read_text())
    assert info["intrinsics_source"].startswith("GUESSED") and info["frames"] == 10
    assert (tmp_path / "trajectory.png").is_file()
    # chained from the model's own frame-to-frame motions
    model = load_model(checkpoint)
    from asanet.eval.odometry import frame_tensors

    expected = model.trajectory(frame_tensors(sorted(frames.iterdir()), model.size))
    np.testing.assert_allclose(poses, expected, atol=1e-9)


def test_odometry_with_intrinsics_writes_tum(checkpoint, tmp_path, capsys):
    video = write_video(tmp_path / "clip.avi", frames=4)
    out = tmp_path / "tum"
    status, _, err = run(capsys, "odometry", "--checkpoint", checkpoint, video, "--out", out, "--format", "tum",
                         "--fps", "20", "--fx", "50", "--fy", "50", "--cx", "35", "--cy", "15", "--quiet")
    assert status == 0 and "GUESSED" not in err
    trajectory = read_trajectory(out / "trajectory.txt", "tum")
    np.testing.assert_allclose(trajectory.timestamps, [0.0, 0.05, 0.1, 0.15])
    assert json.loads((out / "odometry.json").read_text())["intrinsics"][0][0] == 50.0
    status, _, err = run(capsys, "odometry", "--checkpoint", checkpoint, video, "--out", tmp_path / "x", "--fx", "50")
    assert_one_line_error(status, err, "--fx, --fy, --cx and --cy go together")


# --- export ----------------------------------------------------------------------------------
def test_export_agrees_with_eager(checkpoint, tmp_path, capsys):
    status, out, _ = run(capsys, "export", "--checkpoint", checkpoint, "--out", tmp_path)
    assert status == 0 and "max |exported - eager|" in out
    report = json.loads((tmp_path / "export.json").read_text())
    assert report["size"] == [64, 64] and set(report["programs"]) == {"depth", "vo"}
    model = load_model(checkpoint)
    images = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(3))
    depth_program = torch.export.load(str(tmp_path / "depth.pt2")).module()
    torch.testing.assert_close(depth_program(images), model.depth(images), rtol=1e-4, atol=1e-4)
    vo_program = torch.export.load(str(tmp_path / "vo.pt2")).module()
    later = images.flip(-1)
    matrix, _ = vo_program(images, later)
    torch.testing.assert_close(matrix.double(), model.relative_motion(images, later), rtol=1e-4, atol=1e-5)
    status, _, err = run(capsys, "export", "--checkpoint", checkpoint, "--out", tmp_path)
    assert_one_line_error(status, err, "depth.pt2", "--overwrite")


# --- the camera of the user's frames ---------------------------------------------------------
def test_predict_rescales_the_intrinsics_and_warns_where_the_camera_differs(checkpoint, tmp_path, capsys):
    trained = load_model(checkpoint).camera
    (fx, _, cx), (_, fy, cy) = trained["K"][0], trained["K"][1]
    width, height = trained["size"]
    image = tmp_path / "big.png"  # the training camera's view at twice the resolution
    cv2.imwrite(str(image), np.random.default_rng(3).integers(0, 256, (2 * height, 2 * width, 3), dtype=np.uint8))
    same = ["--fx", 2 * fx, "--fy", 2 * fy, "--cx", 2 * cx + 0.5, "--cy", 2 * cy + 0.5]
    status, _, err = run(capsys, "predict", "--checkpoint", checkpoint, image, "--out", tmp_path / "a", *same)
    assert status == 0 and "warning" not in err
    info = json.loads((tmp_path / "a" / "predict.json").read_text())
    np.testing.assert_allclose(info["network_intrinsics"], trained["K"], atol=1e-9)
    assert info["camera_warnings"] == [] and info["trained_camera"]["size"] == [width, height]

    narrow = ["--fx", 3 * fx, "--fy", 3 * fy, "--cx", 2 * cx + 0.5, "--cy", 2 * cy + 0.5]
    status, _, err = run(capsys, "predict", "--checkpoint", checkpoint, image, "--out", tmp_path / "b", *narrow,
                         "--quiet")
    (warning,) = err.strip().splitlines()
    assert status == 0 and warning.startswith("asanet predict: warning: the network was trained at ")
    assert f"fx {1.5 * fx:.1f}, fy {1.5 * fy:.1f} px at the network input" in warning
    assert json.loads((tmp_path / "b" / "predict.json").read_text())["camera_warnings"] == [warning.split(": ", 2)[2]]

    small = tmp_path / "small.png"  # half the network input, and twice as wide as high
    cv2.imwrite(str(small), np.zeros((height // 4, width // 2, 3), np.uint8))
    status, _, err = run(capsys, "predict", "--checkpoint", checkpoint, small, "--out", tmp_path / "c", "--quiet")
    warnings = err.strip().splitlines()
    assert status == 0 and len(warnings) == 2
    assert f"frames are smaller than the {width}x{height} network input" in warnings[0]
    assert "aspect ratio 2.00 differs from 1.00" in warnings[1]


def test_match_training_camera_crops_a_wider_view_to_the_training_camera(checkpoint, tmp_path, capsys):
    trained = load_model(checkpoint).camera
    (fx, _, cx), (_, fy, _) = trained["K"][0], trained["K"][1]
    width, height = trained["size"]
    video = write_video(tmp_path / "wide.avi", frames=3, size=(2 * width, 2 * height))
    wide = ["--fx", fx, "--fy", 2 * fy, "--cx", width - 0.5, "--cy", height - 0.5]  # twice the horizontal view
    status, _, err = run(capsys, "odometry", "--checkpoint", checkpoint, video, "--out", tmp_path / "w", *wide,
                         "--quiet")
    assert status == 0 and "the network was trained at" in err
    status, _, err = run(capsys, "odometry", "--checkpoint", checkpoint, video, "--out", tmp_path / "m", *wide,
                         "--match-training-camera", "--quiet")
    assert status == 0 and "warning" not in err
    info = json.loads((tmp_path / "m" / "odometry.json").read_text())
    x0 = round(width - 0.5 - cx)  # the crop's principal point at the training camera's
    assert info["crop"] == {"x0": x0, "y0": 0, "width": width, "height": 2 * height}
    np.testing.assert_allclose(info["network_intrinsics"], trained["K"], atol=1e-9)
    status, _, err = run(capsys, "odometry", "--checkpoint", checkpoint, video, "--out", tmp_path / "x",
                         "--match-training-camera")
    assert_one_line_error(status, err, "--match-training-camera needs the frames' intrinsics")
