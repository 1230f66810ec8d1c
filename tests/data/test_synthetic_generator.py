"""The synthetic generator: determinism, exact ground truth in the files, self-consistency."""

import filecmp
from dataclasses import replace

import numpy as np
import pytest
import torch

import asanet.ops as ops
from asanet.cli import main
from asanet.data import KittiOdometryDataset
from asanet.data.images import read_depth_png, read_image, read_mask_png
from asanet.data.synthetic import SyntheticConfig, SyntheticSequence, synthetic_intrinsics, write_synthetic_dataset
from asanet.data.synthetic.noise import NoiseBank
from asanet.geometry import read_trajectory
from conftest import SYNTHETIC_CONFIG


def all_files(root):
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


def test_layout_and_same_seed_gives_identical_bytes(synthetic_root, tmp_path):
    files = all_files(synthetic_root)
    assert {str(p) for p in files} >= {
        "sequences/00/image_2/000000.png", "sequences/00/depth/000005.png",
        "sequences/00/dynamic_mask/000003.png", "sequences/00/calib.txt", "poses/00.txt"}
    assert not [p for p in files if p.name.endswith(".tmp")]
    again = tmp_path / "again"
    write_synthetic_dataset(again, SYNTHETIC_CONFIG, workers=2)  # parallel rendering, same bytes
    assert all_files(again) == files
    _, mismatch, errors = filecmp.cmpfiles(synthetic_root, again, [str(p) for p in files], shallow=False)
    assert mismatch == [] and errors == []
    other = tmp_path / "other"
    write_synthetic_dataset(other, replace(SYNTHETIC_CONFIG, frames=3, seed=SYNTHETIC_CONFIG.seed + 1))
    first = "sequences/00/image_2/000000.png"
    assert (other / first).read_bytes() != (synthetic_root / first).read_bytes()


def test_files_hold_the_rendered_ground_truth_exactly(synthetic_root):
    sequence = SyntheticSequence(SYNTHETIC_CONFIG, 0)
    poses = read_trajectory(synthetic_root / "poses" / "00.txt").poses
    np.testing.assert_array_equal(poses, sequence.world_T_camera())
    np.testing.assert_array_equal(poses[0], np.eye(4))
    for frame in range(len(sequence)):
        rendered = sequence.render(frame)
        name = f"{frame:06d}.png"
        stored_depth = read_depth_png(synthetic_root / "sequences/00/depth" / name)
        expected = np.round(rendered.depth * 256.0)
        expected = np.where(expected <= 65535, expected, 0) / 256.0
        np.testing.assert_array_equal(stored_depth, expected.astype(np.float32))
        assert np.all(rendered.depth[rendered.depth > 0] > 0.05)
        np.testing.assert_array_equal(read_mask_png(synthetic_root / "sequences/00/dynamic_mask" / name),
                                      rendered.dynamic_mask)
        image = read_image(synthetic_root / "sequences/00/image_2" / name)
        np.testing.assert_array_equal(image, np.round(rendered.image * 255).astype(np.uint8))


def test_camera_moves_like_a_car(synthetic_root):
    poses = read_trajectory(synthetic_root / "poses" / "00.txt").poses
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert np.all((steps > 0.75) & (steps < 1.25))  # about 1 m per frame
    assert np.all(np.abs(poses[:, 1, 3]) < 0.1)  # height (y, down) stays near 1.65 m above ground
    forward = poses[:, :3, 2]
    assert np.all(forward[:, 2] > 0.99)  # gentle: heading within ~8 degrees over 6 frames


def sky_as_far(depth):
    return torch.where(depth > 0, depth, torch.full_like(depth, 1e4))


def test_warp_with_true_depth_and_pose_explains_static_pixels_only(synthetic_root):
    """The warp (docs/operators.md, inverse_warp) of I_{t+1} into I_t with the generator's depth and relative pose."""
    dataset = KittiOdometryDataset(synthetic_root, size=None)
    next_depths = KittiOdometryDataset(synthetic_root, size=None)
    static_warp, static_identity, moving_warp, consistency = [], [], [], []
    for index in range(len(dataset)):
        sample = dataset[index]
        target_depth = sample["depth_gt"][None]
        # Depth of frame t+1 is the target depth of the next snippet (frame t+1 is its target).
        source_depth = (next_depths[index + 1]["depth_gt"][None] if index + 1 < len(dataset)
                        else read_next_depth(synthetic_root, index + 2))
        source = torch.cat([sample["image_next"][None], sky_as_far(source_depth)], 1)
        result = ops.inverse_warp(source, sky_as_far(target_depth), sample["K"], sample["next_T_tgt"][None, :3])
        warped, sampled_depth = result.warped[:, :3], result.warped[:, 3:]
        relative_gap = (result.z - sampled_depth).abs() / (result.z + sampled_depth)
        error = ops.photometric_error(warped, sample["image"][None])
        identity = ops.photometric_error(sample["image_next"][None], sample["image"][None])
        moving = sample["dynamic_mask_gt"][None] > 0
        seen = (result.valid > 0) & (target_depth > 0)
        static = seen & ~moving & (relative_gap < 0.01)  # not occluded in the source view
        static = erode(static)  # SSIM reads a 3x3 window: all of it must be static and seen
        static_warp.append(error[static])
        static_identity.append(identity[static])
        moving_warp.append(error[seen & moving])
        consistency.append(relative_gap[seen & ~moving])
    static_warp, static_identity = torch.cat(static_warp), torch.cat(static_identity)
    moving_warp, consistency = torch.cat(moving_warp), torch.cat(consistency)
    assert static_warp.numel() > 0.4 * len(dataset) * SYNTHETIC_CONFIG.width * SYNTHETIC_CONFIG.height
    assert moving_warp.numel() > 100, "the fixture should see moving cars"
    assert float(static_warp.mean()) < 0.25 * float(static_identity.mean())
    assert float(moving_warp.mean()) > 3.0 * float(static_warp.mean())
    # True depth and pose: most static points land where the source sees the same surface.
    assert float(consistency.median()) < 2e-3


def erode(mask):
    return -torch.nn.functional.max_pool2d(-mask.float(), 3, 1, 1) > 0.5


def read_next_depth(root, frame):
    depth = read_depth_png(root / "sequences/00/depth" / f"{frame:06d}.png")
    return torch.from_numpy(depth)[None, None]


def test_dataset_sample_from_synthetic_output(synthetic_root):
    sample = KittiOdometryDataset(synthetic_root, size=(64, 24))[0]
    expected_K = np.array(synthetic_intrinsics(64, 24), np.float32)
    np.testing.assert_allclose(sample["K"].numpy(), expected_K, rtol=1e-6)
    assert sample["depth_gt"].shape == (1, 24, 64) and sample["dynamic_mask_gt"].shape == (1, 24, 64)
    assert set(torch.unique(sample["dynamic_mask_gt"]).tolist()) <= {0.0, 1.0}
    assert float((sample["depth_gt"] == 0).float().mean()) > 0.01  # some sky


def test_noise_is_deterministic_filtered_and_not_periodic():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(0, 50, 4000), rng.uniform(0, 50, 4000)
    first = NoiseBank(7).fbm(a, b, 1, 2.0, 0.01)
    np.testing.assert_array_equal(first, NoiseBank(7).fbm(a, b, 1, 2.0, 0.01))
    assert not np.array_equal(first, NoiseBank(8).fbm(a, b, 1, 2.0, 0.01))
    # No lattice period: shifting by one coarse-lattice period (1024 cells) changes the field.
    shifted = NoiseBank(7).fbm(a + 1024 * 2.0, b, 1, 2.0, 0.01)
    assert abs(np.corrcoef(first, shifted)[0, 1]) < 0.3
    # A footprint larger than the fine cells removes them: smoother, lower variance.
    blurred = NoiseBank(7).fbm(a, b, 1, 2.0, 0.01, footprint=np.full(a.shape, 0.5, np.float32))
    assert blurred.std() < first.std()
    assert np.corrcoef(first, blurred)[0, 1] > 0.5


def test_synth_command_and_config_errors(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["synth", "--out", str(out), "--sequences", "1", "--frames", "3", "--size", "40x16",
                 "--movers", "1", "--seed", "4", "--workers", "1"]) == 0
    assert (out / "sequences/00/image_2/000002.png").is_file()
    assert read_image(out / "sequences/00/image_2/000002.png").shape == (16, 40, 3)
    assert main(["synth", "--out", str(out), "--frames", "2"]) == 1
    assert "frames must be an int >= 3" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["synth", "--out", str(out), "--size", "40by16"])
    with pytest.raises(TypeError, match="seed"):
        SyntheticConfig(seed=1.5)


def test_supersampling_changes_colour_only():
    config = SyntheticConfig(sequences=1, frames=3, width=64, height=24, movers=3, seed=11)
    single = SyntheticSequence(config, 0).render(1)
    multi = SyntheticSequence(replace(config, supersample=2), 0).render(1)
    np.testing.assert_array_equal(multi.depth, single.depth)  # ground truth: pixel centres
    np.testing.assert_array_equal(multi.dynamic_mask, single.dynamic_mask)
    difference = np.abs(multi.image - single.image)
    assert 0.0 < difference.mean() < 0.05


def test_long_streets_never_wrap_around_the_ring():
    for seed in range(4):
        sequence = SyntheticSequence(SyntheticConfig(frames=3000, seed=seed), 0)
        travelled = float(sequence.path.arc_length[-1])
        assert abs(sequence.layout.road.curvature) * (travelled + 300.0) <= np.pi


def test_movers_drive_on_their_own():
    """Same-direction cars at another speed, oncoming cars, crossing cars through side streets."""
    from asanet.data.synthetic.layout import FACADE_OFFSET
    from asanet.data.synthetic.trajectory import CROSSING_CLEARANCE, mover_pose

    sequence = SyntheticSequence(SyntheticConfig(frames=400, movers=3, seed=2), 0)
    layout, path = sequence.layout, sequence.path
    assert [m.kind for m in layout.movers] == ["same", "oncoming", "crossing"]
    same, oncoming, crossing = layout.movers
    assert abs(same.speed - 1.0) > 0.3  # not the camera's 1 m/frame

    def position(mover, frame):
        pose = mover_pose(layout, mover, frame, float(path.arc_length[frame]))
        return None if pose is None else pose.translation

    for mover in (same, oncoming):
        step = np.linalg.norm(position(mover, 11) - position(mover, 10))
        assert step == pytest.approx(mover.speed, rel=0.03)  # speed is along the centreline
    on_road = 0
    for frame in range(len(path) - 1):
        here, there = position(crossing, frame), position(crossing, frame + 1)
        if here is None or there is None:
            continue
        s, lateral = layout.road.to_road(here[0], here[2], float(path.arc_length[frame]))
        assert min(abs(s - gap) for gap in layout.side_streets) < 1e-6
        next_s, next_lateral = layout.road.to_road(there[0], there[2], float(path.arc_length[frame + 1]))
        if abs(next_s - s) > 1e-6:  # moving on to another side street: only while hidden
            assert min(abs(lateral), abs(next_lateral)) >= FACADE_OFFSET
        if abs(lateral) < FACADE_OFFSET:  # on the road: moving, and never near the camera
            on_road += 1
            assert s - path.arc_length[frame] > CROSSING_CLEARANCE
            camera_step = path.arc_length[frame + 1] - path.arc_length[frame]
            step = np.linalg.norm(there - here)
            assert step == pytest.approx(abs(crossing.speed) * camera_step, rel=1e-6)
    assert on_road > 10


def test_mover_correspondence_follows_the_cars():
    """The true correspondence of mover pixels warps the next frame onto the target there far better
    than the camera's motion alone with the true depth does, and is NaN off the movers."""
    config = replace(SYNTHETIC_CONFIG, frames=8, seed=5)
    sequence = SyntheticSequence(config, 0)
    K = torch.from_numpy(sequence.K).float()
    world_T_camera = torch.from_numpy(sequence.world_T_camera())
    true_errors, rigid_errors = [], []
    for target in range(config.frames - 1):
        here, there = sequence.render(target), sequence.render(target + 1)
        coords = sequence.mover_correspondence(target, target + 1)
        assert not np.isfinite(coords[~here.dynamic_mask]).any()
        image, image_next = (torch.from_numpy(f.image).permute(2, 0, 1)[None] for f in (here, there))
        depth = torch.from_numpy(np.where(here.depth > 0, here.depth, 1e3)).float()[None, None]
        next_T_target = (torch.linalg.inv(world_T_camera[target + 1]) @ world_T_camera[target]).float()
        rigid = ops.photometric_error(ops.inverse_warp(image_next, depth, K, next_T_target[None, :3]).warped, image)
        grid = torch.from_numpy(coords).float()
        grid = torch.stack([2 * grid[..., 0] / (config.width - 1) - 1, 2 * grid[..., 1] / (config.height - 1) - 1], -1)
        seen = erode(torch.isfinite(grid).all(-1)[None, None] & (grid.abs() <= 1).all(-1)[None, None])
        warped = torch.nn.functional.grid_sample(image_next, torch.nan_to_num(grid, 0.0)[None], align_corners=True)
        true_errors.append(ops.photometric_error(warped, image)[seen])
        rigid_errors.append(rigid[seen])
    true_errors, rigid_errors = torch.cat(true_errors), torch.cat(rigid_errors)
    assert true_errors.numel() > 200, "the sequence should see moving cars"
    assert float(true_errors.mean()) < 0.3 * float(rigid_errors.mean())
