"""Split files on the KITTI raw and odometry layouts: every frame checked up front (missing ones
named with the split line that needs them), both cameras, png and jpg, exported ground truth,
and the Eigen-Zhou split derived from a KITTI raw folder (``asanet kitti-split``)."""

import numpy as np
import pytest
import torch

from asanet.cli import main
from asanet.data import KittiOdometryDataset, KittiRawDataset, read_split
from asanet.data.ground_truth import export_ground_truth_depth, ground_truth_for_split, load_ground_truth_depth
from asanet.data.kitti_odometry import read_odometry_split
from asanet.data.snippets import MissingFilesError
from asanet.data.splits import EIGEN_TEST_DRIVES, eigen_zhou_split, goes_to_validation, write_split_files
from kitti_layouts import CENTRE, FOCAL, IMAGE_SIZE, RAW_DRIVES, STATIC_FRAMES

DRIVE_0001 = "2011_09_26/2011_09_26_drive_0001_sync"
DRIVE_0016 = "2011_09_28/2011_09_28_drive_0016_sync"


def test_the_two_dates_png_and_jpg_and_both_cameras_load(raw_layout):
    root, train, _ = raw_layout
    dataset = KittiRawDataset(root, train, size=(64, 64))
    dataset.check_files()
    assert len(dataset) == 5
    suffixes = [(record.frames[1].parent.parent.name, record.frames[1].suffix) for record in dataset.records]
    assert suffixes == [("image_02", ".png"), ("image_03", ".png"), ("image_02", ".jpg"), ("image_03", ".jpg"),
                        ("image_02", ".png")]
    for index in range(len(dataset)):
        sample = dataset[index]
        assert sample["image"].shape == (3, 64, 64) and 0 <= float(sample["image"].min())
    expected_fx = FOCAL * 64 / IMAGE_SIZE[0]
    assert float(dataset[1]["K"][0, 0]) == pytest.approx(expected_fx)
    assert float(dataset[1]["K"][0, 2]) == pytest.approx((CENTRE[0] + 0.5) * 64 / IMAGE_SIZE[0] - 0.5)
    assert [entry.line for entry in dataset.entries] == [1, 2, 3, 4, 5]


def test_a_missing_neighbour_is_named_with_the_split_line_before_any_snippet_loads(raw_layout, tmp_path):
    root, _, _ = raw_layout
    split = tmp_path / "with_gaps.txt"
    last = next(frames for _, drive, _, frames, _ in RAW_DRIVES if drive.endswith("0016_sync")) - 1
    split.write_text(f"{DRIVE_0001} 2 l\n\n{DRIVE_0016} {last} r\n{DRIVE_0001} 0 l\n")
    dataset = KittiRawDataset(root, split, size=(64, 64))  # the lines parse; the files are checked next
    with pytest.raises(MissingFilesError) as error:
        dataset.check_files()
    message = str(error.value)
    assert message.startswith("2 file(s) that the snippets need are missing")
    assert f"image_03/data/{last + 1:010d}.jpg (needed by {split}, line 3: '{DRIVE_0016} {last} r')" in message
    assert f"(needed by {split}, line 4: '{DRIVE_0001} 0 l')" in message
    assert len(message.splitlines()) == 1


def test_missing_scans_are_required_only_where_asked(raw_layout, tmp_path):
    root, _, _ = raw_layout
    lines = [f"{DRIVE_0001} 2 l", f"{DRIVE_0016} 2 l"]  # drive 0016 has no velodyne_points
    with pytest.raises(MissingFilesError, match=r"velodyne_points/data/0000000002.bin \(needed by split lines, line 2"):
        KittiRawDataset(root, lines, size=(64, 64), load_depth=True).check_files()
    available = KittiRawDataset(root, lines, size=(64, 64), load_depth="available")
    available.check_files()
    assert torch.count_nonzero(available[0]["depth_gt"]) > 0
    assert torch.count_nonzero(available[1]["depth_gt"]) == 0  # no ground truth: skipped by the depth metrics


def test_exported_ground_truth_is_checked_against_the_split(raw_layout, tmp_path):
    root, _, val = raw_layout
    exported = export_ground_truth_depth(root, val, tmp_path / "gt_depths.npz")
    entries = read_split(val, root)
    maps = ground_truth_for_split(exported, entries, str(val))
    dataset = KittiRawDataset(root, val, size=(64, 64), depth_maps=maps)
    from_scans = KittiRawDataset(root, val, size=(64, 64), load_depth=True)
    torch.testing.assert_close(dataset[0]["depth_gt"], from_scans[0]["depth_gt"])
    with pytest.raises(ValueError, match=r"exported from another split: its entry 1"):
        ground_truth_for_split(exported, read_split([f"{DRIVE_0001} 2 l", f"{DRIVE_0001} 6 l"]), "other")
    right = [f"{DRIVE_0001} 5 l", f"{DRIVE_0001} 6 r"]
    np.savez(tmp_path / "right.npz", split_lines=np.array(right), depth_00000=maps[0], depth_00001=maps[1])
    with pytest.raises(ValueError, match=r"other, line 2: a right-camera line .* camera 2's depth"):
        ground_truth_for_split(tmp_path / "right.npz", read_split(right), "other")
    assert len(load_ground_truth_depth(exported)) == 2


def test_odometry_split_lines_both_cameras_and_missing_frames(odometry_layout, tmp_path):
    split = tmp_path / "odom_train.txt"
    split.write_text("0 1 l\n3 2 r\n")
    entries = read_odometry_split(split)
    assert [(e.sequence, e.frame, e.camera, e.line) for e in entries] == [("00", 1, 2, 1), ("03", 2, 3, 2)]
    dataset = KittiOdometryDataset(odometry_layout, split=split, size=(64, 64))
    dataset.check_files()
    assert dataset.records[1].frames[1] == odometry_layout / "sequences" / "03" / "image_3" / "000002.png"
    # camera 3's poses: camera 0's moved by the 0.48 m of P3 (calib.txt), the motion itself unchanged
    sample = dataset[1]
    np.testing.assert_allclose(sample["next_T_tgt"][:3, 3].numpy(), [-0.02, 0.0, -1.0], atol=1e-5)
    split.write_text("0 1 l\n5 3 r\n")
    with pytest.raises(MissingFilesError, match=rf"image_3/000004.png \(needed by {split}, line 2: '5 3 r'\)"):
        KittiOdometryDataset(odometry_layout, split=split, size=(64, 64)).check_files()
    split.write_text("0 1 left\n")
    with pytest.raises(ValueError, match=r"line 1: expected '<sequence> <frame> l\|r'"):
        read_odometry_split(split)
    both = KittiOdometryDataset(odometry_layout, ["00", "01"], camera=[2, 3], size=(64, 64))
    assert len(both) == 2 * 2 * 2  # two sequences, two cameras, frames 1 and 2 of 4


def test_the_derived_eigen_zhou_split(raw_layout, tmp_path):
    root, _, _ = raw_layout
    split = eigen_zhou_split(root, val_fraction=0.3)
    assert split.test_drives == ["2011_09_28/2011_09_28_drive_0002_sync"]
    assert "2011_09_28_drive_0002" in EIGEN_TEST_DRIVES and len(EIGEN_TEST_DRIVES) == 28
    assert split.drives == [DRIVE_0001, DRIVE_0016] and split.without_speed == [DRIVE_0016]
    lines = sorted(split.train + split.val)
    # frames with both neighbours, both cameras; the static frame of drive 0001 left out (its OXTS speed)
    expected = sorted(f"{drive} {frame} {side}" for drive, count in ((DRIVE_0001, 8), (DRIVE_0016, 6))
                      for frame in range(1, count - 1) for side in "lr"
                      if not (drive == DRIVE_0001 and frame in STATIC_FRAMES))
    assert lines == expected and split.static_frames == 2 * len(STATIC_FRAMES)
    assert all(goes_to_validation(line, 0.3) for line in split.val)
    assert not any(goes_to_validation(line, 0.3) for line in split.train)
    assert split.val and split.train  # both shares hold lines at this fraction
    train_path, val_path = write_split_files(tmp_path / "derived", split)
    assert [entry.text() for entry in read_split(train_path, root)] == split.train
    assert len(read_split(val_path, root)) == len(split.val)
    assert not list((tmp_path / "derived").glob("*.tmp*"))
    with pytest.raises(ValueError, match="no KITTI raw drives"):
        eigen_zhou_split(tmp_path / "derived")


def test_the_kitti_split_command(raw_layout, tmp_path, capsys):
    root, _, _ = raw_layout
    out = tmp_path / "splits"
    arguments = ["kitti-split", "--data", str(root), "--out", str(out), "--cameras", "l", "--min-speed", "0"]
    assert main(arguments) == 0
    printed = capsys.readouterr().out
    assert "1 Eigen test drives and 0 static frames left out" in printed
    lines = (out / "train_files.txt").read_text().splitlines() + (out / "val_files.txt").read_text().splitlines()
    assert len(lines) == 6 + 4 and all(line.endswith(" l") for line in lines)
    assert main(arguments) == 1
    assert "train_files.txt exists; pass --overwrite" in capsys.readouterr().err
