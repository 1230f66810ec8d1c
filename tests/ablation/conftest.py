"""Tiny synthetic data (3 sequences of 8 frames at 64x64: 2 trained on, 1 held out) and a tiny base
configuration for the ablation tests: 3 epochs, 1 to 3 phases, 64x64, batch 2, 2 validation snippets."""

from pathlib import Path

import pytest

from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset

#: Frames per sequence: 6 snippets each.
FRAMES = 8

#: The base of the end-to-end tests: the ``small`` preset's choices at 64x64, one epoch per phase.
TINY_BASE = """\
data: {size: [64, 64], val_max_snippets: 2}
model: {precision: float32}
optim: {batch_size: 2, learning_rate: 2.0e-4, lr_decay_epochs: 1}
objective: {auto_mask: true, auto_mask_ego_motion: false, disparity_smoothness_weight: 0.01}
schedule: {phases: [1, 2, 3], epochs_per_phase: [1, 1, 1], auto_mask_phases: [2, 3]}
logging: {log_every: 1, checkpoint_every: 0}
"""


@pytest.fixture(scope="session")
def ablation_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ablation_synth")
    write_synthetic_dataset(
        root, SyntheticConfig(sequences=3, frames=FRAMES, width=64, height=64, movers=4, seed=3), workers=1
    )
    return root


@pytest.fixture(scope="session")
def tiny_base(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("ablation_base") / "base.yaml"
    path.write_text(TINY_BASE)
    return path
