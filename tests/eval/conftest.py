"""A tiny synthetic dataset and a checkpoint trained on it for a few steps, shared by the tests of
the commands that take a checkpoint (eval-depth, eval-odometry, predict, odometry, export)."""

from pathlib import Path

import pytest

from asanet import cli
from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset

#: Frames per sequence of the tiny dataset (64x64, 3 sequences: 2 trained on, 1 held out).
FRAMES = 10


@pytest.fixture(scope="session")
def command_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth")
    write_synthetic_dataset(
        root, SyntheticConfig(sequences=3, frames=FRAMES, width=64, height=64, movers=4, seed=7), workers=1
    )
    return root


@pytest.fixture(scope="session")
def checkpoint(command_data, tmp_path_factory) -> Path:
    """``checkpoints/last.pt`` of a run through phases 1-3, one step each, at 64x64."""
    run = tmp_path_factory.mktemp("run")
    status = cli.main([
        "train", "--data", str(command_data), "--config", "small", "--size", "64x64", "--phases", "1,2,3",
        "--epochs-per-phase", "1", "--set", "schedule.max_steps_per_epoch=1", "--set", "data.val_max_snippets=2",
        "--quiet", "--out", str(run), "--overwrite",
    ])
    assert status == 0
    path = run / "checkpoints" / "last.pt"
    assert path.is_file()
    return path
