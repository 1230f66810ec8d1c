"""The three-phase trainer: freezing, optimiser state, refused resumes, DDP, budgets (faults: test_faults.py)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from asanet.train.checkpoint import CheckpointError, checkpoint_path, load_checkpoint
from asanet.train.config import load_config
from asanet.train.trainer import Trainer, train
from train_testing import (
    cli_arguments,
    run_cli,
    state_of,
    subprocess_environment,
    tiny_config,
)

HERE = Path(__file__).resolve().parent


def test_phase_two_changes_only_the_motion_field_decoder(tiny_data, tmp_path):
    config = tiny_config(tiny_data, tmp_path / "run", schedule={"phases": [2], "epochs_per_phase": [1]})
    trainer = Trainer(config)
    before = state_of(trainer.system)
    trainer.run()
    after = state_of(trainer.system)
    changed = {name for name in before if not torch.equal(before[name], after[name])}
    assert changed, "phase 2 trained nothing"
    assert all(name.startswith("motion_net.motion_field_decoder.") for name in changed), sorted(changed)[:5]
    frozen_buffers = [name for name in before if "running_" in name or "num_batches_tracked" in name]
    assert frozen_buffers and not any(name in changed for name in frozen_buffers)
    assert any(name.startswith("motion_net.motion_field_decoder.") for name in changed)


def test_optimiser_state_is_kept_across_phases(tiny_data, tmp_path):
    config = tiny_config(tiny_data, tmp_path / "run", schedule={"phases": [1, 2, 3], "epochs_per_phase": [1, 1, 1]})
    trainer = Trainer(config)
    trainer.run()
    names = {id(p): name for name, p in trainer.system.named_parameters()}
    steps = {}
    for group in trainer.optimizer.param_groups:
        for parameter in group["params"]:
            state = trainer.optimizer.state.get(parameter)
            steps[names[id(parameter)]] = int(state["step"]) if state else 0
    depth = next(name for name in steps if name.startswith("depth_net."))
    field = next(name for name in steps if name.startswith("motion_net.motion_field_decoder."))
    # Depth trains in phases 1 and 3 (2 + 2 steps), the motion field in 2 and 3: one Adam throughout.
    assert steps[depth] == 4 and steps[field] == 4


def test_auto_mask_applies_only_in_its_phases_and_after_the_warm_up(tiny_data, tmp_path):
    out = tmp_path / "run"
    config = tiny_config(
        tiny_data,
        out,
        objective={"auto_mask": True},
        schedule={"auto_mask_phases": [2, 3], "auto_mask_warmup_steps": 5},
        logging={"log_every": 1},
    )
    train(config)
    steps = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    used = {record["step"]: (record["phase"], record["auto_mask"]) for record in steps if "auto_mask" in record}
    # Phase 1: steps 1-2 (off: not its phase); phase 2: 3-4 (off: warm-up); phase 3: 5 (off), 6 (on).
    assert used == {1: (1, False), 2: (1, False), 3: (2, False), 4: (2, False), 5: (3, False), 6: (3, True)}


def test_run_writes_its_folder_and_validates_before_the_first_step(tiny_data, tmp_path):
    out = tmp_path / "run"
    config = tiny_config(
        tiny_data,
        out,
        logging={"validate": True, "log_every": 1},
        schedule={"phases": [1, 3], "epochs_per_phase": [1, 1]},
    )
    summary = train(config)
    metrics = json.loads((out / "metrics.json").read_text())["validations"]
    assert metrics[0]["label"] == "untrained" and metrics[0]["step"] == 0 and len(metrics) == 3
    for key in ("abs_rel_static", "abs_rel_moving", "cosine_prev", "cosine_next", "dynamic_iou"):
        assert key in summary
    lines = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    steps = [line for line in lines if line["event"] == "step"]
    assert [line["step"] for line in steps] == [1, 2, 3, 4]
    assert {"photometric", "geometric", "disparity_smoothness", "lr", "steps_per_s"} <= set(steps[0])
    assert "motion_smoothness" in steps[-1]
    assert (out / "config.yaml").is_file() and checkpoint_path(out).is_file()
    with pytest.raises(ValueError, match="already holds a run"):
        Trainer(config)


def test_partial_last_batch_and_learning_rate_drop(tiny_data, tmp_path):
    # 12 training snippets in batches of 5: 5, 5, 2.
    config = tiny_config(
        tiny_data,
        tmp_path / "run",
        optim={"batch_size": 5, "lr_decay_epochs": 1},
        schedule={"phases": [1], "epochs_per_phase": [2], "max_steps_per_epoch": 0},
    )
    trainer = Trainer(config)
    assert trainer._steps_in_epoch() == 3
    trainer.run()
    assert trainer.step == 6
    assert trainer.optimizer.param_groups[0]["lr"] == pytest.approx(1e-5)


def test_resume_refuses_a_corrupt_truncated_or_foreign_checkpoint(tiny_data, tmp_path):
    out = tmp_path / "run"
    assert run_cli(*cli_arguments(tiny_data, out, steps_per_epoch=1, checkpoint_every=0)).returncode == 0
    good = checkpoint_path(out)
    good_bytes = good.read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good_bytes[: len(good_bytes) // 2])
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(os.urandom(4096))
    for broken in (truncated, garbage):
        result = run_cli(*cli_arguments(tiny_data, out, 1, 0), "--resume", str(broken))
        assert result.returncode == 1
        assert "Traceback" not in result.stderr and str(broken) in result.stderr
    # Another configuration: refused, naming the difference.
    other = run_cli(*cli_arguments(tiny_data, out, 1, 0), "--set", "optim.learning_rate=0.5", "--resume", str(good))
    assert other.returncode == 1 and "learning_rate" in other.stderr
    assert good.read_bytes() == good_bytes, "a refused resume must not touch the good checkpoint"


def test_time_budget_ends_with_a_validation_and_a_checkpoint(tiny_data, tmp_path):
    out = tmp_path / "run"
    config = tiny_config(
        tiny_data,
        out,
        schedule={"phases": [1], "epochs_per_phase": [1], "max_steps_per_epoch": 0, "max_minutes": 0.0001},
        logging={"validate": True},
    )
    trainer = Trainer(config)
    trainer.run()
    assert trainer.step == 1  # the budget ran out after the first step
    validations = json.loads((out / "metrics.json").read_text())["validations"]
    assert validations[-1]["label"].endswith("(time budget)")
    assert load_checkpoint(checkpoint_path(out))["step"] == 1


@pytest.mark.skipif(not torch.distributed.is_available(), reason="torch.distributed is not available")
def test_two_process_torchrun_averages_the_same_gradients_as_one_process(tiny_data, tmp_path):
    environment = subprocess_environment(OMP_NUM_THREADS="1")
    script = HERE / "ddp_gradients.py"
    single = tmp_path / "single.pt"
    result = subprocess.run(
        [sys.executable, str(script), str(tiny_data), str(tmp_path / "one"), str(single)],
        capture_output=True,
        text=True,
        timeout=300,
        env=environment,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    double = tmp_path / "double.pt"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--standalone",
            "--nproc_per_node",
            "2",
            str(script),
            str(tiny_data),
            str(tmp_path / "two"),
            str(double),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=environment,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    one, two = torch.load(single, weights_only=True), torch.load(double, weights_only=True)
    assert one.keys() == two.keys() and len(one) > 10
    for name in one:
        torch.testing.assert_close(two[name], one[name], rtol=1e-9, atol=1e-12)
    assert any(float(gradient.abs().max()) > 0 for gradient in one.values())


def test_configuration_files_overrides_and_errors(tmp_path):
    path = tmp_path / "config.yaml"
    path.write_text("optim:\n  learning_rate: 3e-4\nschedule:\n  phases: [1, 3]\n  epochs_per_phase: [4, 2]\n")
    config = load_config(path, {"data": {"root": "x"}})
    assert config.optim.learning_rate == 3e-4 and config.schedule.phases == [1, 3] and config.data.root == "x"
    assert config.optim.batch_size == 4  # defaults where the file is silent
    assert load_config("small").data.size == [160, 64]
    from asanet.train.config import parse_override

    assert parse_override("optim.learning_rate=1e-4") == {"optim": {"learning_rate": 1e-4}}
    assert parse_override("data.root=runs/x") == {"data": {"root": "runs/x"}}
    with pytest.raises(ValueError, match="optim.learnin_rate"):
        load_config(None, {"optim": {"learnin_rate": 1}})
    with pytest.raises(ValueError, match="epochs_per_phase"):
        load_config(None, {"schedule": {"phases": [1, 2]}})
    with pytest.raises(ValueError, match="schedule.auto_mask_phases"):
        load_config(None, {"schedule": {"auto_mask_phases": [0, 4]}})
    with pytest.raises(ValueError, match="pose_network 'resnet'"):
        load_config(None, {"model": {"pose_network": "resnet"}})
    with pytest.raises(FileNotFoundError):
        load_config(tmp_path / "missing.yaml")
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(ValueError, match="broken.json"):
        load_config(broken)


def test_a_checkpoint_from_before_a_configuration_key_is_refused_naming_the_key(tmp_path):
    from asanet.train.checkpoint import check_same_config
    from asanet.train.config import config_to_dict, identity_of

    now = config_to_dict(load_config("small"))
    older = json.loads(json.dumps(now))
    del older["schedule"]["auto_mask_phases"]
    with pytest.raises(CheckpointError, match="schedule.auto_mask_phases"):
        check_same_config(identity_of(older), identity_of(now), tmp_path / "old.pt")


def test_cli_help_and_bad_options():
    environment = subprocess_environment()
    helped = subprocess.run(
        [sys.executable, "-m", "asanet.cli", "train", "--help"],
        capture_output=True,
        text=True,
        env=environment,
        timeout=120,
    )
    assert helped.returncode == 0 and "--max-minutes" in helped.stdout and "--resume" in helped.stdout
    for bad, message in (
        (["--phases", "3,1"], "phases"),
        (["--size", "64"], "WIDTHxHEIGHT"),
        (["--batch-size", "0"], "positive"),
    ):
        result = run_cli("--data", "nowhere", *bad)
        assert result.returncode == 2 and message in result.stderr
    missing = run_cli("--data", "/nonexistent/data", "--quiet")
    assert missing.returncode == 1 and "Traceback" not in missing.stderr and "/nonexistent/data" in missing.stderr


def test_checkpoint_error_is_a_value_error():
    assert issubclass(CheckpointError, ValueError)


def test_pretrained_encoders_come_from_a_local_torchvision_file(tiny_data, tmp_path):
    from asanet.networks import ResNetEncoder

    torch.manual_seed(5)
    imagenet = ResNetEncoder(18).state_dict()  # torchvision's parameter names
    imagenet["fc.weight"], imagenet["fc.bias"] = torch.zeros(1000, 512), torch.zeros(1000)
    path = tmp_path / "resnet18.pth"
    torch.save(imagenet, path)
    config = tiny_config(tiny_data, tmp_path / "run", model={"pretrained": str(path)})
    system = Trainer(config).system
    assert torch.equal(system.depth_net.encoder.conv1.weight, imagenet["conv1.weight"])
    stacked = imagenet["conv1.weight"].repeat(1, 2, 1, 1) / 2  # two stacked images (docs/method.md, networks)
    torch.testing.assert_close(system.motion_net.encoder.conv1.weight, stacked, rtol=0, atol=0)
