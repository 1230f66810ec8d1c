"""The trainer's data paths (asanet.train.data) on the KITTI raw, KITTI odometry and video
layouts: the dataset recognised from the folder, every file checked before the first step,
validation that matches the data, and a 3-step ``asanet train`` of each preset's data path."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

import asanet
from asanet.data.snippets import MissingFilesError
from asanet.train.config import load_config
from asanet.train.data import build_datasets, describe_data, detect_dataset, video_split

PYTHON_DIR = __import__("pathlib").Path(asanet.__file__).resolve().parents[1]
#: A 64x64 run of batch 2 without a progress bar, each validation on at most 4 snippets.
TINY = ["--size", "64x64", "--batch-size", "2", "--quiet", "--set", "data.val_max_snippets=4"]


def train_command(*arguments, timeout=600):
    """``asanet train ARGUMENTS`` in a subprocess (the command line, as a user runs it)."""
    import os

    environment = dict(os.environ, PYTHONPATH=str(PYTHON_DIR) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "asanet.cli", "train", *map(str, arguments)], capture_output=True,
                          text=True, timeout=timeout, env=environment)


def assert_no_nan_written(run):
    for name in ("metrics.json", "log.jsonl"):
        text = (run / name).read_text()
        assert "NaN" not in text and "Infinity" not in text, name


def validations(run) -> list[dict]:
    return json.loads((run / "metrics.json").read_text())["validations"]


def test_the_dataset_is_recognised_from_the_folder(raw_layout, odometry_layout, video_layout, tmp_path):
    root, _, _ = raw_layout
    assert detect_dataset(root) == "kitti_raw"
    assert detect_dataset(odometry_layout) == "kitti_odometry"
    assert detect_dataset(video_layout) == "videos"
    assert detect_dataset(video_layout / "drive_a.avi") == "videos"
    assert detect_dataset(video_layout / "walk") == "videos"
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"no data recognised in .*empty: not the KITTI odometry layout"):
        detect_dataset(tmp_path / "empty")
    with pytest.raises(ValueError, match=r"notes.txt is a file"):
        detect_dataset(video_layout / "notes.txt")
    with pytest.raises(FileNotFoundError, match="nowhere"):
        detect_dataset(tmp_path / "nowhere")


def test_kitti_raw_split_files_with_velodyne_validation(raw_layout):
    root, train, _ = raw_layout
    data = load_config("kitti-eigen-zhou", {"data": {"root": str(root), "train_split": str(train),
                                                     "size": [64, 64]}}).data
    train_set, val_set = build_datasets(data, seed=0)
    assert len(train_set) == 5 and len(val_set) == 2  # val_files.txt beside train_files.txt
    assert val_set.load_depth and "depth_gt" in val_set[0]
    assert train_set.camera["size"] == [64, 64] and train_set.camera["image_size"] == [96, 40]
    assert "validation" in describe_data(data) and str(train) in describe_data(data)


def test_a_missing_neighbour_stops_the_run_before_its_first_step(raw_layout, tmp_path):
    root, train, _ = raw_layout
    split = tmp_path / "gap.txt"
    split.write_text(train.read_text() + "2011_09_26/2011_09_26_drive_0001_sync 7 l\n")
    data = load_config(None, {"data": {"root": str(root), "dataset": "kitti_raw", "train_split": str(split),
                                       "size": [64, 64]}}).data
    with pytest.raises(MissingFilesError, match=rf"0000000008.png \(needed by {split}, line 6: "):
        build_datasets(data, seed=0)
    run = tmp_path / "run"
    result = train_command("--data", root, "--dataset", "kitti_raw", "--train-split", split, "--out", run, *TINY)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    (error,) = [line for line in result.stderr.splitlines() if "error" in line]
    assert f"needed by {split}, line 6: '2011_09_26/2011_09_26_drive_0001_sync 7 l'" in error
    assert not run.exists()  # refused before the run folder is written


def test_the_kitti_eigen_zhou_preset_trains_on_kitti_raw_from_the_command_line(raw_layout, tmp_path):
    root, train, _ = raw_layout
    run = tmp_path / "run"
    # phases 1, 2, 3 of one step each: 3 steps
    result = train_command("--config", "kitti-eigen-zhou", "--data", root, "--train-split", train, "--out", run,
                           "--epochs-per-phase", "1", "--set", "schedule.max_steps_per_epoch=1", *TINY)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "data: KITTI raw" in result.stdout and "AbsRel" in result.stdout.splitlines()[-1]
    checks = validations(run)
    assert [v["step"] for v in checks] == [0, 1, 2, 3]
    for check in checks:
        assert check["depth_ground_truth"] is True and math.isfinite(check["abs_rel_all"])
        assert check["depth"]["all"]["images"] == 2
    assert_no_nan_written(run)
    config = (run / "config.yaml").read_text()
    assert "dataset: kitti_raw" in config and f"train_split: {train}" in config


def test_the_kitti_eigen_zhou_preset_derives_its_split_from_the_folder(raw_layout, tmp_path):
    root, _, _ = raw_layout
    run = tmp_path / "run"
    result = train_command("--config", "kitti-eigen-zhou", "--data", root, "--out", run, "--phases", "1",
                           "--epochs-per-phase", "1", "--set", "schedule.max_steps_per_epoch=3", *TINY)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "an Eigen-Zhou split derived from the folder" in result.stdout
    assert "1 Eigen test drives and 2 static frames left out" in result.stdout
    assert validations(run)[-1]["step"] == 3
    assert_no_nan_written(run)


def test_the_kitti_odometry_preset_validates_on_poses_without_depth(odometry_layout, tmp_path):
    run = tmp_path / "run"
    result = train_command("--config", "kitti-odometry", "--data", odometry_layout, "--out", run,
                           "--epochs-per-phase", "1", "--set", "schedule.max_steps_per_epoch=3", *TINY)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "sequences 00, 01, 02, 03, 04, 05, 06, 07, 08 (cameras l, r), validation 09, 10" in result.stdout
    assert "no ground-truth depth" in result.stdout.splitlines()[-1]
    checks = validations(run)
    assert [v["step"] for v in checks] == [0, 3] and all(v["phase"] == 1 for v in checks)
    for check in checks:
        assert check["depth_ground_truth"] is False and check["note"] == "no ground-truth depth"
        assert "abs_rel_all" not in check and "depth" not in check
        assert math.isfinite(check["cosine_prev"]) and math.isfinite(check["cosine_next"])
    assert_no_nan_written(run)
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert [r["note"] for r in log if r["event"] == "validation"] == ["no ground-truth depth"] * 2


def test_videos_train_from_the_command_line_and_refuse_missing_intrinsics(video_layout, tmp_path):
    run, cache = tmp_path / "run", tmp_path / "cache"
    missing = train_command("--data", video_layout, "--out", run, *TINY)
    assert missing.returncode == 1 and "videos need the camera's intrinsics" in missing.stderr
    result = train_command("--data", video_layout, "--fx", "50", "--fy", "50", "--cx", "47.3", "--cy", "19.6",
                           "--cache-dir", cache, "--out", run, "--phases", "1", "--epochs-per-phase", "1",
                           "--set", "schedule.max_steps_per_epoch=3", *TINY)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "training drive_a.avi, drive_b.avi; validation walk" in result.stdout
    assert validations(run)[-1]["depth_ground_truth"] is False
    assert_no_nan_written(run)
    assert len(list(cache.glob("*/frames.json"))) == 2  # both videos decoded once, the frame folder read directly
    assert "dataset: videos" in (run / "config.yaml").read_text()


def test_the_held_out_default_is_the_last_source_not_trained_on(video_layout):
    def split(**fields):
        return video_split(load_config(None, {"data": {"root": str(video_layout), **fields}}).data)

    assert split() == (["drive_a.avi", "drive_b.avi"], ["walk"])
    assert split(train_sequences=["drive_a", "walk"]) == (["drive_a", "walk"], ["drive_b.avi"])
    assert split(train_sequences=["drive_a", "drive_b", "walk"]) == (["drive_a", "drive_b", "walk"], [])
    assert split(val_sequences=["drive_a"]) == (["drive_b.avi", "walk"], ["drive_a"])
    with pytest.raises(ValueError, match=r"sequence 'drive_c' not a video or frame folder in .* \(found drive_a.avi"):
        split(train_sequences=["drive_c"])


def test_the_frame_offsets_follow_data_stride(raw_layout, video_layout, tmp_path):
    root, _, _ = raw_layout
    split = tmp_path / "stride.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0001_sync 2 l\n2011_09_28/2011_09_28_drive_0016_sync 3 r\n")
    data = load_config(None, {"data": {"root": str(root), "dataset": "kitti_raw", "train_split": str(split),
                                       "size": [64, 64], "stride": 2}}).data
    train_set, _ = build_datasets(data, seed=0)
    frames = [[(path.parent.parent.name, path.stem) for path in record.frames] for record in train_set.dataset.records]
    assert frames == [[("image_02", f"{n:010d}") for n in (0, 2, 4)], [("image_03", f"{n:010d}") for n in (1, 3, 5)]]
    split.write_text("2011_09_26/2011_09_26_drive_0001_sync 6 l\n")  # 6 + 2 is past the drive's 8 frames
    with pytest.raises(MissingFilesError, match=rf"0000000008.png \(needed by {split}, line 1: "):
        build_datasets(data, seed=0)
    videos = load_config(None, {"data": {"root": str(video_layout), "intrinsics": [50, 50, 47.3, 19.6],
                                         "size": [64, 64], "stride": 2, "cache_dir": str(tmp_path / "cache")}}).data
    train_set, val_set = build_datasets(videos, seed=0)
    assert len(train_set) == (7 - 4) + (5 - 4) and len(val_set) == 5 - 4
