"""benchmarks/moving_object_bounds.py on a tiny synthetic run: the bounds it prints are fractions
that the JSON keeps, and data written with another seed is refused."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import asanet
from asanet import cli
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
    assert [row["variant"] for row in saved["fitted"]] == [line.split("  precision")[0].strip()
                                                           for line in result.stdout.splitlines()[1:]]
    for row in saved["fitted"]:
        assert all(0.0 <= row[key] <= 1.0 for key in ("recall", "iou", "share"))
        # precision is undefined (null) only where nothing was selected
        assert (row["precision"] is None) == (row["share"] == 0.0)
        assert row["precision"] is None or 0.0 <= row["precision"] <= 1.0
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
