"""KITTI raw: split files, calibration, Velodyne ground truth (docs/evaluation.md, depth) and the export command."""

import numpy as np
import pytest
import torch

from asanet.cli import main
from asanet.data import KittiRawDataset, load_ground_truth_depth, read_split, velodyne_depth
from asanet.data.calibration import raw_projection, velodyne_to_image
from asanet.data.velodyne import project_velodyne, read_velodyne_points
from conftest import (
    RAW_CENTRE,
    RAW_DATE,
    RAW_DRIVE,
    RAW_FOCAL,
    RAW_SIZE,
    VELO_TO_CAM_TRANSLATION,
    write_raw_calibration,
)


def expected_velodyne_depth(frame):
    """The fixture's points: camera depth d at (10, 5) and 12 (nearest of two) at (60, 30); the
    stored value is the Velodyne forward distance x = d - T_z."""
    expected = np.zeros((RAW_SIZE[1], RAW_SIZE[0]), np.float32)
    expected[5, 10] = 7.0 + frame - VELO_TO_CAM_TRANSLATION[2]
    expected[30, 60] = 12.0 - VELO_TO_CAM_TRANSLATION[2]
    return expected


def test_velodyne_projection_lands_points_at_known_pixels(kitti_raw):
    root, _ = kitti_raw
    scan = root / RAW_DATE / RAW_DRIVE / "velodyne_points" / "data" / "0000000002.bin"
    depth = velodyne_depth(root / RAW_DATE, scan, camera=2)
    assert depth.shape == (RAW_SIZE[1], RAW_SIZE[0])
    np.testing.assert_allclose(depth, expected_velodyne_depth(2), atol=1e-4)
    assert np.count_nonzero(depth) == 2  # behind and outside points dropped, duplicate merged


def test_velodyne_projection_matrix_composition(kitti_raw):
    root, _ = kitti_raw
    matrix, size = velodyne_to_image(root / RAW_DATE, camera=2)
    assert size == RAW_SIZE  # (width, height)
    point = np.array([10.0, 1.0, -0.5, 1.0])  # forward, left, up
    camera = np.array([-1.0, 0.5, 10.0]) + VELO_TO_CAM_TRANSLATION
    pixel = matrix @ point
    np.testing.assert_allclose(pixel[:2] / pixel[2], RAW_FOCAL * camera[:2] / camera[2] + RAW_CENTRE, atol=1e-9)


def test_project_velodyne_keeps_nearest_of_duplicates():
    matrix = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0]])  # u = x / z, v = y / z
    points = np.array([
        [4.0, 4.0, 2.0, 1.0],  # (u, v) = (2, 2) -> pixel (1, 1), depth 4
        [6.0, 6.0, 3.0, 1.0],  # same pixel, farther: dropped
        [9.0, 0.0, 3.0, 1.0],  # (3, 0) -> row -1: outside
        [3.0, 9.0, 1.0, 1.0],  # (3, 9) -> (2, 8): outside a 4x4 image
    ])
    depth = project_velodyne(points, matrix, (4, 4))
    assert depth[1, 1] == pytest.approx(4.0)
    assert np.count_nonzero(depth) == 1


def test_split_file_parsing_and_errors(kitti_raw, tmp_path):
    root, split = kitti_raw
    entries = read_split(split, root)
    assert [(e.folder, e.frame, e.camera) for e in entries] == [
        (f"{RAW_DATE}/{RAW_DRIVE}", 1, 2), (f"{RAW_DATE}/{RAW_DRIVE}", 3, 3)]
    bad = tmp_path / "bad_split.txt"
    bad.write_text(f"{RAW_DATE}/{RAW_DRIVE} 1 l\n{RAW_DATE}/2011_09_26_drive_9999_sync 4 l\n")
    with pytest.raises(FileNotFoundError, match=r"bad_split.txt, line 2: drive folder .*drive_9999_sync"):
        read_split(bad, root)
    bad.write_text(f"{RAW_DATE}/{RAW_DRIVE} one l\n")
    with pytest.raises(ValueError, match=r"bad_split.txt, line 1: expected"):
        read_split(bad, root)
    with pytest.raises(FileNotFoundError, match="missing_split.txt"):
        read_split(tmp_path / "missing_split.txt", root)


def test_dataset_reads_png_and_jpg_snippets_with_scaled_intrinsics(kitti_raw):
    root, split = kitti_raw
    dataset = KittiRawDataset(root, split, size=(48, 20), load_depth=True)
    assert len(dataset) == 2
    left, right = dataset[0], dataset[1]
    for sample in (left, right):
        for key in ("image_prev", "image", "image_next", "image_aug"):
            assert sample[key].shape == (3, 20, 48) and sample[key].dtype == torch.float32
            assert 0.0 <= float(sample[key].min()) and float(sample[key].max()) <= 1.0
        assert sample["depth_gt"].shape == (1, 20, 48)
    expected_K = np.array([[RAW_FOCAL * 0.5, 0, (RAW_CENTRE[0] + 0.5) * 0.5 - 0.5],
                           [0, RAW_FOCAL * 0.5, (RAW_CENTRE[1] + 0.5) * 0.5 - 0.5], [0, 0, 1]])
    np.testing.assert_allclose(left["K"].numpy(), expected_K, rtol=1e-6)
    # Sparse ground truth is moved to the output pixel containing each point, not averaged away.
    assert torch.count_nonzero(left["depth_gt"]) == 2
    assert float(left["depth_gt"].max()) == pytest.approx(12.0 - VELO_TO_CAM_TRANSLATION[2], abs=1e-4)


def test_dataset_raises_on_missing_and_corrupt_frames(kitti_raw):
    root, split = kitti_raw
    frames = root / RAW_DATE / RAW_DRIVE / "image_02" / "data"
    (frames / "0000000002.png").unlink()
    dataset = KittiRawDataset(root, split, size=(48, 20))
    with pytest.raises(FileNotFoundError, match="0000000002.png"):
        dataset[0]
    (frames / "0000000000.png").write_bytes(b"not a png at all")
    with pytest.raises(ValueError, match="0000000000.png"):
        KittiRawDataset(root, [f"{RAW_DATE}/{RAW_DRIVE} 1 l"], size=(48, 20))[0]


def test_calibration_without_p_rect_02_names_the_file(kitti_raw):
    root, split = kitti_raw
    write_raw_calibration(root / RAW_DATE, with_p_rect_02=False)
    with pytest.raises(ValueError, match=r"calib_cam_to_cam.txt: no 'P_rect_02:'"):
        raw_projection(root / RAW_DATE / "calib_cam_to_cam.txt", 2)
    with pytest.raises(ValueError, match="calib_cam_to_cam.txt"):
        KittiRawDataset(root, split)


def test_damaged_velodyne_scan_names_the_file(tmp_path):
    scan = tmp_path / "0000000000.bin"
    scan.write_bytes(b"\x00" * 10)
    with pytest.raises(ValueError, match="0000000000.bin"):
        read_velodyne_points(scan)


def test_export_gt_depth_command_writes_once_and_reads_back(kitti_raw, tmp_path, capsys):
    root, split = kitti_raw
    out = tmp_path / "gt" / "gt_depths.npz"
    arguments = ["export-gt-depth", "--data-path", str(root), "--split-file", str(split), "--out", str(out)]
    assert main(arguments) == 0
    depths = load_ground_truth_depth(out)
    assert len(depths) == 2
    np.testing.assert_allclose(depths[0], expected_velodyne_depth(1), atol=1e-4)
    np.testing.assert_allclose(depths[1], expected_velodyne_depth(3), atol=1e-4)  # camera 2 always
    stamp = out.stat().st_mtime_ns
    assert main(arguments) == 0 and out.stat().st_mtime_ns == stamp  # exists: not rewritten
    assert "exists" in capsys.readouterr().out
    assert not [p for p in out.parent.iterdir() if p.name.endswith(".tmp")]
