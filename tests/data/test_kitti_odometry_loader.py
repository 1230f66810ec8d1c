"""KITTI odometry layout: calib.txt, poses, snippets and errors."""

import numpy as np
import pytest
import torch

from asanet.data import KittiOdometryDataset
from asanet.data.calibration import odometry_projection
from conftest import ODOMETRY_CAMERA_2_OFFSET, ODOMETRY_K, ODOMETRY_SIZE, odometry_poses


def test_snippets_images_intrinsics_and_poses(kitti_odometry):
    dataset = KittiOdometryDataset(kitti_odometry, sequences=["00"], size=(40, 16))
    assert len(dataset) == 3  # frames 1..3 have both neighbours
    sample = dataset[1]
    assert sample["image"].shape == (3, 16, 40)
    K = ODOMETRY_K.copy()
    K[0, 0] *= 0.5
    K[1, 1] *= 0.5
    K[0, 2] = (K[0, 2] + 0.5) * 0.5 - 0.5
    K[1, 2] = (K[1, 2] + 0.5) * 0.5 - 0.5
    np.testing.assert_allclose(sample["K"].numpy(), K, rtol=1e-6)
    # Camera 2 poses = camera 0 poses composed with the P2 offset: X_2 = X_0 + t_2.
    poses = odometry_poses(5)
    c0_T_c2 = np.eye(4)
    c0_T_c2[:3, 3] = -ODOMETRY_CAMERA_2_OFFSET
    w_T_c2 = poses @ c0_T_c2
    expected_prev = np.linalg.inv(w_T_c2[1]) @ w_T_c2[2]
    expected_next = np.linalg.inv(w_T_c2[3]) @ w_T_c2[2]
    np.testing.assert_allclose(sample["prev_T_tgt"].numpy(), expected_prev, atol=1e-6)
    np.testing.assert_allclose(sample["next_T_tgt"].numpy(), expected_next, atol=1e-6)
    assert "depth_gt" not in sample  # no depth folder in real KITTI odometry


def test_original_size_and_integer_sequence_names(kitti_odometry):
    dataset = KittiOdometryDataset(kitti_odometry, sequences=[0], size=None, stride=2)
    assert len(dataset) == 1
    assert dataset[0]["image"].shape == (3, ODOMETRY_SIZE[1], ODOMETRY_SIZE[0])
    np.testing.assert_allclose(dataset[0]["K"].numpy(), ODOMETRY_K, rtol=1e-6)


def test_calib_without_p2_names_the_file(kitti_odometry):
    calib = kitti_odometry / "sequences" / "00" / "calib.txt"
    calib.write_text("\n".join(line for line in calib.read_text().splitlines() if not line.startswith("P2")))
    with pytest.raises(ValueError, match=r"calib.txt: no 'P2:' entry"):
        odometry_projection(calib, 2)
    with pytest.raises(ValueError, match="calib.txt"):
        KittiOdometryDataset(kitti_odometry)


def test_missing_frame_and_corrupt_image_name_the_file(kitti_odometry):
    images = kitti_odometry / "sequences" / "00" / "image_2"
    (images / "000003.png").write_bytes(b"\x89PNG garbage")
    dataset = KittiOdometryDataset(kitti_odometry, load_ground_truth=False)
    with pytest.raises(ValueError, match="000003.png"):
        dataset[1]
    (images / "000003.png").unlink()
    with pytest.raises(FileNotFoundError, match="000003.png"):
        dataset[1]


def test_missing_sequence_and_pose_count_mismatch(kitti_odometry):
    with pytest.raises(FileNotFoundError, match="sequences/07"):
        KittiOdometryDataset(kitti_odometry, sequences=["07"])
    poses = kitti_odometry / "poses" / "00.txt"
    poses.write_text("".join(poses.read_text().splitlines(keepends=True)[:4]))
    with pytest.raises(ValueError, match="00.txt has 4 poses"):
        KittiOdometryDataset(kitti_odometry)


def test_data_loader_batches_snippets(kitti_odometry):
    dataset = KittiOdometryDataset(kitti_odometry, size=(40, 16))
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=3)))
    assert batch["image"].shape == (3, 3, 16, 40)
    assert batch["K"].shape == (3, 3, 3)
    assert batch["next_T_tgt"].shape == (3, 4, 4)


def test_resized_frame_cache_returns_the_same_snippets_without_decoding(kitti_odometry, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    plain = KittiOdometryDataset(kitti_odometry, size=(40, 16))[0]
    cached = KittiOdometryDataset(kitti_odometry, size=(40, 16), cache_dir=cache)
    first = cached[0]
    assert len(list(cache.glob("*.npz"))) == 3 and not list(cache.glob("*.tmp"))

    def no_decoding(path):
        raise AssertionError(f"decoded {path} although it is cached")

    monkeypatch.setattr("asanet.data.images.read_image", no_decoding)
    second = cached[0]
    for key in ("image_prev", "image", "image_next", "K"):
        torch.testing.assert_close(first[key], plain[key])
        torch.testing.assert_close(second[key], plain[key])
