"""Tiny synthetic data in the KITTI odometry layout for the trainer tests (3 sequences, 64x64), and
the final weights of an uninterrupted ``asanet train`` run on it (``train_testing.cli_arguments``),
which every interrupted-and-resumed run must reproduce bit for bit."""

import pytest

from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset
from train_testing import cli_arguments, final_weights, run_cli

#: Frames per sequence: 6 snippets each.
FRAMES = 8


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    write_synthetic_dataset(
        root, SyntheticConfig(sequences=3, frames=FRAMES, width=64, height=64, movers=2, seed=3), workers=1
    )
    return root


@pytest.fixture(scope="session")
def straight_run(tiny_data, tmp_path_factory):
    """The final weights of ``asanet train`` with ``cli_arguments`` defaults, never interrupted."""
    out = tmp_path_factory.mktemp("straight") / "run"
    result = run_cli(*cli_arguments(tiny_data, out))
    assert result.returncode == 0, result.stderr[-2000:]
    return final_weights(out)
