"""Video files and frame folders with user intrinsics."""

import os

import cv2
import numpy as np
import pytest
import torch

from asanet.data import VideoDataset, read_intrinsics_file
from asanet.data import video as video_module
from asanet.data.video import MANIFEST_NAME, VideoFolderDataset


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


def test_a_folder_of_videos_and_frame_folders(video_layout, tmp_path):
    dataset = VideoFolderDataset(video_layout, (50.0, 40.0, 47.5, 19.5), size=(64, 64), cache_dir=tmp_path / "cache")
    assert [source.name for source in dataset.sources] == ["drive_a.avi", "drive_b.avi", "walk"]  # notes.txt skipped
    assert len(dataset) == 5 + 3 + 3
    dataset.check_files()
    sample = dataset[len(dataset) - 1]
    assert sample["image"].shape == (3, 64, 64)
    np.testing.assert_allclose(sample["K"][0].numpy(), [50.0 * 64 / 96, 0.0, 48.0 * 64 / 96 - 0.5], rtol=1e-6)
    chosen = VideoFolderDataset(video_layout, (50.0, 40.0, 47.5, 19.5), names=["walk", "drive_b"], size=(64, 64))
    assert [source.name for source in chosen.sources] == ["walk", "drive_b.avi"]
    with pytest.raises(ValueError, match=r"no video or frame folder named 'drive_c' .*found drive_a.avi"):
        VideoFolderDataset(video_layout, (50.0, 40.0, 47.5, 19.5), names=["drive_c"])


def test_one_intrinsics_line_per_video(video_layout, tmp_path):
    table = tmp_path / "cameras.txt"
    table.write_text("drive_a.avi: 50 40 47.5 19.5\ndrive_b: 60 60 47.5 19.5\nwalk: 70 0 40 0 70 20 0 0 1\n")
    dataset = VideoFolderDataset(video_layout, table, size=None)
    focal = {record.frames[1][0]: record.K[0, 0] for record in dataset.records}
    assert focal == {0: 50.0, 1: 60.0, 2: 70.0}
    table.write_text("drive_a.avi: 50 40 47.5 19.5\n")
    with pytest.raises(ValueError, match=r"cameras.txt: no intrinsics for 'drive_b.avi'"):
        VideoFolderDataset(video_layout, table)
    table.write_text("K: 50 0 47.5 0 40 19.5 0 0 1\n")  # one camera for all
    assert {float(r.K[1, 1]) for r in VideoFolderDataset(video_layout, table).records} == {40.0}


def test_a_video_is_decoded_once_into_the_cache(video_layout, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    first = VideoFolderDataset(video_layout, (50.0, 40.0, 47.5, 19.5), names=["drive_a"], size=(64, 64),
                               cache_dir=cache)
    (folder,) = list(cache.iterdir())
    assert sorted(p.name for p in folder.iterdir()) == [f"{i:06d}.png" for i in range(7)] + [MANIFEST_NAME]
    assert not [p for p in folder.iterdir() if ".tmp" in p.name]

    def no_decoding(path):
        raise AssertionError(f"{path} decoded again")

    monkeypatch.setattr(video_module, "_open_video", no_decoding)
    again = VideoFolderDataset(video_layout, (50.0, 40.0, 47.5, 19.5), names=["drive_a"], size=(64, 64),
                               cache_dir=cache)
    torch.testing.assert_close(again[2]["image"], first[2]["image"])
    monkeypatch.undo()
    (folder / MANIFEST_NAME).unlink()  # an interrupted decode: no manifest, decoded again
    VideoFolderDataset(video_layout, (50.0, 40.0, 47.5, 19.5), names=["drive_a"], size=(64, 64), cache_dir=cache)
    assert (folder / MANIFEST_NAME).is_file()
    os.utime(video_layout / "drive_a.avi", ns=(1, 1))  # a changed video gets a folder of its own
    VideoFolderDataset(video_layout, (50.0, 40.0, 47.5, 19.5), names=["drive_a"], size=(64, 64), cache_dir=cache)
    assert len(list(cache.iterdir())) == 2
    # the cached frames are the decoded ones
    memory = VideoFolderDataset(video_layout, (50.0, 40.0, 47.5, 19.5), names=["drive_a"], size=(64, 64))
    torch.testing.assert_close(memory[2]["image"], first[2]["image"], atol=1 / 255, rtol=0)
