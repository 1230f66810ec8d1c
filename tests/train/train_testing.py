"""Helpers shared by the trainer tests (test_trainer.py, test_faults.py): tiny configurations, the
``asanet train`` command in a subprocess, checkpoints' weights, and poisoned data.

Imported by name (``from train_testing import ...``): keep the module name unique among the tests.
"""

import os
import subprocess
import sys
from pathlib import Path

import torch

import asanet
from asanet.train.checkpoint import checkpoint_path, load_checkpoint
from asanet.train.config import load_config

#: Where this process imported asanet from (the source tree or the installed package): the
#: subprocesses below import the same one.
PYTHON_DIR = Path(asanet.__file__).resolve().parents[1]


def subprocess_environment(**extra) -> dict:
    """The environment of a subprocess that imports the asanet this process imported."""
    return dict(os.environ, PYTHONPATH=str(PYTHON_DIR) + os.pathsep + os.environ.get("PYTHONPATH", ""), **extra)


def tiny_config(root, out, **sections):
    """A 64x64 run of 2 steps per epoch, no validation, no progress bar; ``sections`` update it."""
    values = {
        "data": {"root": str(root), "size": [64, 64], "val_max_snippets": 2, "augment": True},
        "optim": {"batch_size": 2, "learning_rate": 1e-4},
        "schedule": {"phases": [1, 2, 3], "epochs_per_phase": [1, 1, 1], "max_steps_per_epoch": 2},
        "logging": {"out": str(out), "progress": False, "validate": False, "checkpoint_every": 0},
    }
    for section, update in sections.items():
        values.setdefault(section, {}).update(update)
    return load_config(None, values)


def state_of(module):
    return {name: tensor.detach().clone() for name, tensor in module.state_dict().items()}


def run_cli(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "asanet.cli", "train", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=subprocess_environment(),
    )


def cli_arguments(data, out, steps_per_epoch=4, checkpoint_every=2):
    return [
        "--data",
        str(data),
        "--size",
        "64x64",
        "--batch-size",
        "2",
        "--quiet",
        "--out",
        str(out),
        "--phases",
        "1,3",
        "--set",
        "schedule.epochs_per_phase=[1,1]",
        "--set",
        f"schedule.max_steps_per_epoch={steps_per_epoch}",
        "--set",
        f"logging.checkpoint_every={checkpoint_every}",
        "--set",
        "logging.log_every=1",
        "--set",
        "logging.validate=false",
        "--set",
        "data.val_max_snippets=2",
    ]


def final_weights(out):
    return load_checkpoint(checkpoint_path(out))["models"]["system"]


def assert_same_weights(expected: dict, got: dict) -> None:
    """Two state dicts hold bitwise the same tensors."""
    assert expected.keys() == got.keys()
    for name in expected:
        assert torch.equal(expected[name], got[name]), name


def poison_samples(monkeypatch, dataset_type, after: int) -> None:
    """Samples of ``dataset_type`` (the trainer's snippets) after the first ``after`` hold NaN images."""
    original = dataset_type.__getitem__
    calls = {"count": 0}

    def poisoned(self, index):
        sample = original(self, index)
        calls["count"] += 1
        if calls["count"] > after:
            sample["image"] = torch.full_like(sample["image"], float("nan"))
        return sample

    monkeypatch.setattr(dataset_type, "__getitem__", poisoned)
