"""benchmarks/moving_object_bounds.py on a tiny synthetic run: the bounds it prints are fractions
that the JSON keeps, and data written with another seed is refused."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

import asanet
from asanet import cli, ops
from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "moving_object_bounds.py"
PACKAGE_PARENT = Path(asanet.__file__).resolve().parents[1]
SEED = 4


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    data, run = tmp_path_factory.mktemp("synth"), tmp_path_factory.mktemp("run")
    write_synthetic_dataset(data, SyntheticConfig(sequences=2, frames=6, width=64, height=64, movers=6, seed=SEED),
                            workers=1)
    status = cli.main(["train", "--data", str(data), "--config", "small", "--size", "64x64", "--phases", "1",
                       "--epochs-per-phase", "1", "--set", "schedule.max_steps_per_epoch=1",
                       "--set", "data.val_max_snippets=2", "--quiet", "--out", str(run), "--overwrite"])
    assert status == 0
    return data, run


def bounds(data, run, *extra):
    return subprocess.run(
        [sys.executable, str(SCRIPT), "--checkpoint", str(run), "--data", str(data), "--movers", "6",
         "--snippets", "2", "--steps", "2", *extra],
        capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(PACKAGE_PARENT)},
    )


def test_bounds_are_fractions_and_kept_in_the_json(tiny_run, tmp_path):
    data, run = tiny_run
    result = bounds(data, run, "--seed", str(SEED), "--json", str(tmp_path / "bounds.json"))
    assert result.returncode == 0, result.stderr
    saved = json.loads((tmp_path / "bounds.json").read_text())
    true = saved["true_correspondence"]
    assert true["mover_pixels"] > 0
    assert 0.0 <= true["recall_with_floor"] <= true["recall"] <= 1.0
    printed = [line for line in result.stdout.splitlines() if "  precision" in line]
    assert [row["variant"] for row in saved["fitted"]] == [line.split("  precision")[0].strip() for line in printed]
    for flow in saved["residual_displacement"].values():
        assert 0.0 <= flow["median_px"] <= flow["p90_px"]
        assert flow["within_1px"] + flow["beyond_2px"] <= 1.0
    for row in saved["fitted"]:
        assert all(0.0 <= row[key] <= 1.0 for key in ("recall", "iou", "share"))
        # precision is undefined (null) only where nothing was selected
        assert (row["precision"] is None) == (row["share"] == 0.0)
        assert row["precision"] is None or 0.0 <= row["precision"] <= 1.0
        # "moved" keeps the pixels of M_dynamic whose field warp is over a pixel from the rigid one
        assert row["moved_share"] <= row["share"] and row["moved_recall"] <= row["recall"]
    movers_only = [row for row in saved["fitted"] if "movers only" in row["variant"]]
    # A field fit on the true movers changes nothing elsewhere: what it selects is on them or beside them
    # (the SSIM window of a mover's neighbour sees the mover).
    assert all(row["share"] <= 2 * true["mover_pixels"] / (2 * 64 * 64) + 1e-9 for row in movers_only)


def test_data_of_another_seed_is_refused(tiny_run):
    data, run = tiny_run
    result = bounds(data, run, "--seed", str(SEED + 1))
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    assert f"--seed {SEED + 1}" in result.stderr


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("moving_object_bounds", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        del sys.modules[spec.name]


@pytest.mark.parametrize("sigma", [1.0, 2.0, 4.0])
def test_gaussian_blur_is_opencvs(script, sigma):
    """The coarse-to-fine stages blur as cv2.GaussianBlur does (the same taps, edges reflected
    without repeating the edge pixel), per channel, and keep a constant image constant."""
    images = torch.rand(2, 3, 40, 56, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    blurred = script.gaussian_blur(images, sigma)
    size = 2 * int(3 * sigma) + 1
    for b in range(2):
        expected = cv2.GaussianBlur(images[b].permute(1, 2, 0).numpy(), (size, size), sigma,
                                    borderType=cv2.BORDER_REFLECT_101)
        np.testing.assert_allclose(blurred[b].permute(1, 2, 0).numpy(), expected, atol=1e-12)
    flat = torch.full((1, 3, 20, 30), 0.3, dtype=torch.float64)
    torch.testing.assert_close(script.gaussian_blur(flat, sigma), flat)
    assert script.gaussian_blur(images, 0.0) is images


class _KnownCorrespondence:
    """A stand-in generator whose "mover" is a block of pixels with the given correspondence."""

    def __init__(self, coords):
        self.coords = coords

    def mover_correspondence(self, target, source):
        return self.coords[0 if source < target else 1]


def test_true_correspondence_error_keeps_the_background_beside_a_mover(script):
    """Where the true correspondence equals the rigid warp, its error is the rigid warp's, at the
    block's border too: the SSIM window beside the mover samples the background where the rigid
    warp puts it, not at a filler coordinate."""
    generator = torch.Generator().manual_seed(1)
    height, width = 24, 32
    batch = {key: torch.rand(1, 3, height, width, generator=generator, dtype=torch.float64)
             for key in ("image", "image_prev", "image_next")}
    depth = 5.0 + torch.rand(1, 1, height, width, generator=generator, dtype=torch.float64)
    K = torch.tensor([[20.0, 0.0, 15.5], [0.0, 20.0, 11.5], [0.0, 0.0, 1.0]], dtype=torch.float64)[None]
    poses = [torch.eye(4, dtype=torch.float64)[None].clone() for _ in range(2)]
    poses[0][0, 0, 3], poses[1][0, 0, 3] = 0.3, -0.2
    warps = [ops.inverse_warp(batch[key], depth, K, pose) for key, pose in zip(("image_prev", "image_next"), poses)]
    block = torch.zeros(height, width, dtype=torch.bool)
    block[8:14, 10:18] = True
    truth = [np.where(block[..., None].numpy(), w.coords[0].permute(1, 2, 0).numpy(), np.nan) for w in warps]
    error = script.true_correspondence_error(batch, _KnownCorrespondence(truth), 5, 0.85, [w.coords for w in warps])
    rigid = torch.stack([ops.photometric_error(w.warped, batch["image"], 0.85)[0, 0] for w in warps]).amin(0)
    torch.testing.assert_close(error[block], rigid[block])
    assert torch.isinf(error[~block]).all()
