"""KITTI/TUM trajectory files and nearest-timestamp association."""

from __future__ import annotations

import numpy as np
import pytest

from asanet import geometry
from asanet.geometry.reference import quaternion_to_rotation
from geometry_test_data import TRAJECTORIES, kitti_poses, random_drive, requires_trajectories


@requires_trajectories
def test_read_kitti_matches_numpy_loadtxt():
    trajectory = geometry.read_trajectory(TRAJECTORIES / "KITTI_00_gt.txt", "kitti")
    assert trajectory.timestamps is None
    np.testing.assert_array_equal(trajectory.poses, kitti_poses("gt"))


@requires_trajectories
def test_read_tum_skips_comments_and_builds_rotations():
    trajectory = geometry.read_trajectory(TRAJECTORIES / "freiburg1_xyz-groundtruth.txt", "tum")
    rows = np.loadtxt(TRAJECTORIES / "freiburg1_xyz-groundtruth.txt")  # '#' lines are comments
    assert trajectory.poses.shape == (len(rows), 4, 4)
    np.testing.assert_array_equal(trajectory.timestamps, rows[:, 0])
    np.testing.assert_array_equal(trajectory.poses[:, :3, 3], rows[:, 1:4])
    np.testing.assert_allclose(trajectory.poses[:, :3, :3], quaternion_to_rotation(rows[:, 4:]), atol=1e-14)


@pytest.mark.parametrize("format", ["kitti", "tum"])
def test_write_read_round_trip_is_exact(tmp_path, format):
    poses = random_drive(np.random.default_rng(9), 25)
    timestamps = 1305031100.0 + 0.0333 * np.arange(25)
    path = tmp_path / f"trajectory.{format}.txt"
    geometry.write_trajectory(path, poses, format, timestamps=timestamps if format == "tum" else None)
    back = geometry.read_trajectory(path, format)
    if format == "kitti":
        np.testing.assert_array_equal(back.poses, poses)
    else:
        np.testing.assert_array_equal(back.timestamps, timestamps)
        np.testing.assert_array_equal(back.poses[:, :3, 3], poses[:, :3, 3])
        np.testing.assert_allclose(back.poses[:, :3, :3], poses[:, :3, :3], atol=1e-14)
    assert geometry.detect_trajectory_format(path) == format
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left behind


def test_write_accepts_a_trajectory_and_needs_timestamps_for_tum(tmp_path):
    poses = random_drive(np.random.default_rng(1), 5)
    geometry.write_trajectory(tmp_path / "a.txt", geometry.Trajectory(poses, np.arange(5.0)), "tum")
    np.testing.assert_array_equal(geometry.read_trajectory(tmp_path / "a.txt", "tum").timestamps, np.arange(5.0))
    with pytest.raises(ValueError, match="tum format needs timestamps"):
        geometry.write_trajectory(tmp_path / "b.txt", poses, "tum")
    with pytest.raises(ValueError, match="format must be one of"):
        geometry.write_trajectory(tmp_path / "b.txt", poses, "euroc")
    with pytest.raises(ValueError, match=r"timestamps must have shape \(5,\)"):
        geometry.write_trajectory(tmp_path / "b.txt", poses, "tum", timestamps=np.arange(4.0))


KITTI_LINE = "1 0 0 0 0 1 0 0 0 0 1 0"
TUM_LINE = "0.5 1 2 3 0 0 0 1"


@pytest.mark.parametrize(
    "format, lines, line_number, message",
    [
        ("kitti", [KITTI_LINE, "1 0 0 0 0 1 0 0 0 0 1"], 2,
         "expected 12 numbers per line for the kitti format, got 11"),
        ("kitti", [KITTI_LINE, "", "1 0 0 0 0 1 0 x 0 0 1 0"], 3, "'x' is not a number"),
        ("kitti", ["1 0 0 0 0 1 0 0 0 0 1 nan"], 1, "NaN or infinity"),
        ("kitti", [KITTI_LINE, "2 0 0 0 0 1 0 0 0 0 1 0"], 2, "the 3x3 block is not a rotation"),
        ("kitti", [KITTI_LINE, "-1 0 0 0 0 1 0 0 0 0 1 0"], 2, "not a rotation"),
        ("tum", ["# comment", TUM_LINE, "1.0 1 2 3 0 0 0 0"], 3, "quaternion .* is zero"),
        ("tum", [TUM_LINE, "0.4 1 2 3 0 0 0 1"], 2, "timestamps must increase"),
        ("tum", [TUM_LINE, KITTI_LINE], 2, "expected 8 numbers per line for the tum format, got 12"),
    ],
)
def test_malformed_lines_name_file_and_line(tmp_path, format, lines, line_number, message):
    path = tmp_path / "broken.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=f"broken.txt:{line_number}: .*{message}"):
        geometry.read_trajectory(path, format)


def test_empty_and_missing_files(tmp_path):
    (tmp_path / "empty.txt").write_text("# nothing\n\n")
    with pytest.raises(ValueError, match="empty.txt: the file holds no poses"):
        geometry.read_trajectory(tmp_path / "empty.txt", "tum")
    with pytest.raises(FileNotFoundError):
        geometry.read_trajectory(tmp_path / "missing.txt", "kitti")


def brute_force_association(reference, query, max_difference):
    """Nearest reference for each query by exhaustive search, then one-to-one by distance."""
    pairs = []
    for j, stamp in enumerate(query):
        i = int(np.argmin(np.abs(reference - stamp)))
        if abs(reference[i] - stamp) <= max_difference:
            pairs.append((abs(reference[i] - stamp), j, i))
    taken, kept = set(), []
    for _, j, i in sorted(pairs):
        if i not in taken:
            taken.add(i)
            kept.append((i, j))
    kept.sort(key=lambda pair: pair[1])
    return np.array([i for i, _ in kept], dtype=np.int64), np.array([j for _, j in kept], dtype=np.int64)


def test_association_matches_brute_force():
    rng = np.random.default_rng(4)
    reference = np.sort(rng.uniform(0, 10, 300))
    query = np.sort(rng.uniform(-0.5, 10.5, 120))
    for max_difference in (0.005, 0.02, 1.0):
        got = geometry.associate_timestamps(reference, query, max_difference)
        expected = brute_force_association(reference, query, max_difference)
        np.testing.assert_array_equal(got[0], expected[0])
        np.testing.assert_array_equal(got[1], expected[1])
        assert len(set(got[0].tolist())) == len(got[0])


def test_association_rejects_bad_input():
    with pytest.raises(ValueError, match="reference must be a non-empty"):
        geometry.associate_timestamps([], [1.0])
    with pytest.raises(ValueError, match="max_difference must be a non-negative"):
        geometry.associate_timestamps([1.0], [1.0], -1)
    with pytest.raises(ValueError, match="must be a Trajectory with timestamps"):
        geometry.associate_trajectories(
            geometry.Trajectory(np.tile(np.eye(4), (3, 1, 1))),
            geometry.Trajectory(np.tile(np.eye(4), (3, 1, 1)), np.arange(3.0)),
        )
    far = geometry.Trajectory(np.tile(np.eye(4), (3, 1, 1)), np.arange(3.0))
    near = geometry.Trajectory(np.tile(np.eye(4), (3, 1, 1)), np.arange(3.0) + 100)
    with pytest.raises(ValueError, match="no timestamps of gt and est are within"):
        geometry.associate_trajectories(far, near)
