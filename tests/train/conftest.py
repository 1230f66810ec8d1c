"""Tiny synthetic data in the KITTI odometry layout for the trainer tests (3 sequences, 64x64)."""

import pytest

from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset

#: Frames per sequence: 6 snippets each.
FRAMES = 8


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    write_synthetic_dataset(
        root, SyntheticConfig(sequences=3, frames=FRAMES, width=64, height=64, movers=2, seed=3), workers=1
    )
    return root
