"""benchmarks/moving_object_variants.py on a tiny synthetic run: a variant continues the base
run's phase-1 state exactly, and the curves it prints are kept in its JSON."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset
from asanet.train.checkpoint import load_checkpoint
from asanet.train.trainer import Trainer

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "moving_object_variants.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("moving_object_variants", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        del sys.modules[spec.name]


@pytest.fixture(scope="module")
def runs(script, tmp_path_factory):
    data, out = tmp_path_factory.mktemp("synth"), tmp_path_factory.mktemp("variants")
    write_synthetic_dataset(data, SyntheticConfig(sequences=2, frames=6, width=64, height=64, movers=6, seed=3),
                            workers=1)
    train_args = ["--data", str(data), "--config", "small", "--size", "64x64", "--epochs-per-phase", "1",
                  "--set", "schedule.max_steps_per_epoch=2", "--set", "data.val_max_snippets=2"]
    assert script.main(["--out", str(out), "--variants", "as_it_is,floors", "--", *train_args]) == 0
    return out, train_args


def test_a_variant_without_options_repeats_the_base_run(script, runs, tmp_path):
    out, train_args = runs
    trainer = Trainer(script.variant_config(train_args, tmp_path / "same", ()), overwrite=True)
    assert script.continue_from(trainer, load_checkpoint(out / "as_it_is" / script.PHASE1_STATE)) == []
    base = json.loads((out / "curves.json").read_text())["curves"]["as_it_is"]
    assert [row["phase"] for row in base] == [1, 1, 2, 3]  # untrained, then the end of each epoch
    assert trainer.step == base[1]["step"] > 0 and trainer.epoch == 1
    trainer.run()
    assert script.curve(trainer) == base


def test_curves_are_kept_and_phase_one_is_shared(script, runs):
    out, _ = runs
    saved = json.loads((out / "curves.json").read_text())
    assert saved["variants"]["floors"] == list(script.VARIANTS["floors"]) and saved["variants"]["as_it_is"] == []
    base, floors = saved["curves"]["as_it_is"], saved["curves"]["floors"]
    assert floors[:2] == base[:2]  # the untrained networks and the end of phase 1
    assert [row["step"] for row in floors] == [row["step"] for row in base]
    for row in floors:
        assert 0.0 <= row["dynamic_share"] <= 1.0 and row["abs_rel_static"] > 0


def test_unknown_variants_and_its_own_flags_are_refused(script, tmp_path):
    with pytest.raises(SystemExit, match="unknown"):
        script.main(["--out", str(tmp_path), "--variants", "as_it_is,nonsense", "--", "--data", "x"])
    with pytest.raises(SystemExit, match="--out and --resume"):
        script.main(["--out", str(tmp_path), "--", "--data", "x", "--out", "y"])
    with pytest.raises(SystemExit, match="after --"):
        script.main(["--out", str(tmp_path)])
