"""Video files and frame folders with user intrinsics."""

import cv2
import numpy as np
import pytest

from asanet.data import VideoDataset, read_intrinsics_file


def write_frames(folder, count, size=(64, 24)):
    folder.mkdir()
    rng = np.random.default_rng(2)
    frames = [rng.integers(0, 256, size=(size[1], size[0], 3), dtype=np.uint8) for _ in range(count)]
    for index, frame in enumerate(frames):
        cv2.imwrite(str(folder / f"frame_{index:04d}.png"), frame)
    return frames


def test_frame_folder_with_four_intrinsics(tmp_path):
    write_frames(tmp_path / "frames", 5)
    dataset = VideoDataset(tmp_path / "frames", (50.0, 40.0, 31.5, 11.5), size=(32, 12))
    assert len(dataset) == 3
    sample = dataset[2]
    assert sample["image"].shape == (3, 12, 32)
    np.testing.assert_allclose(sample["K"].numpy(), [[25.0, 0, 15.5], [0, 20.0, 5.5], [0, 0, 1]], rtol=1e-6)


def test_video_file_decoding(tmp_path):
    frames = write_frames(tmp_path / "frames", 6)
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 24))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for frame in frames:
        writer.write(frame)
    writer.release()
    calib = tmp_path / "intrinsics.txt"
    calib.write_text("50 40 31.5 11.5\n")
    dataset = VideoDataset(video, calib, size=None)
    assert len(dataset) == 4
    sample = dataset[0]
    assert sample["image"].shape == (3, 24, 64)
    # MJPG is lossy: frames match their sources loosely, and differ from the other frames.
    decoded = (sample["image"].permute(1, 2, 0).numpy() * 255)[..., ::-1]
    assert np.abs(decoded - frames[1]).mean() < np.abs(decoded - frames[3]).mean()


def test_unopenable_video_and_bad_intrinsics_name_the_file(tmp_path):
    fake = tmp_path / "broken.mp4"
    fake.write_text("not a video")
    with pytest.raises(ValueError, match="broken.mp4"):
        VideoDataset(fake, (50, 40, 31.5, 11.5))
    calib = tmp_path / "calib.txt"
    calib.write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(ValueError, match="calib.txt"):
        read_intrinsics_file(calib)
    calib.write_text("P2: 70 0 30 0 0 70 12 0 0 0 1 0\n")
    np.testing.assert_allclose(read_intrinsics_file(calib), [[70, 0, 30], [0, 70, 12], [0, 0, 1]])
    with pytest.raises(ValueError, match="expected 4 numbers"):
        VideoDataset(tmp_path, (1.0, 2.0, 3.0))
    with pytest.raises(FileNotFoundError, match="nowhere.mp4"):
        VideoDataset(tmp_path / "nowhere.mp4", (50, 40, 31.5, 11.5))
