"""``asanet ablate`` refuses bad inputs before it writes anything: one error line naming the input."""

from pathlib import Path

import pytest
import yaml

from asanet import cli
from asanet.ablation.rows import Budget
from asanet.ablation.run import AblationOptions, plan_ablation
from asanet.train.config import config_to_dict

GOOD = {"--data": "{data}", "--rows": "monodepth2,full", "--steps": "9", "--seeds": "1", "--out": "out"}

#: (case, changes to GOOD (None: leave the option out), extra arguments, exit status, what the error line holds)
CASES = [
    ("unknown-row", {"--rows": "monodepth2,mystery"}, [], 1,
     "--rows: unknown row(s) mystery; known rows: monodepth2, +geometric, +asanet, full, paper"),
    ("repeated-row", {"--rows": "full,full"}, [], 1, "--rows: row(s) full named twice"),
    ("empty-row-name", {"--rows": "full,"}, [], 2, "argument --rows: expected row names separated by commas"),
    ("no-budget", {"--steps": None}, [], 2, "one of the arguments --steps --minutes is required"),
    ("both-budgets", {}, ["--minutes", "5"], 2, "argument --minutes: not allowed with argument --steps"),
    ("zero-steps", {"--steps": "0"}, [], 2, "argument --steps: expected a positive integer, got '0'"),
    ("negative-minutes", {"--steps": None}, ["--minutes", "-2"], 2,
     "argument --minutes: expected a positive number, got '-2'"),
    ("steps-not-split", {"--rows": "full,paper", "--steps": "100"}, [], 1,
     "--steps 100: every row splits its steps into epochs of equal length, and full (9 epochs), paper (30 epochs) "
     "cannot; give a multiple of 90, e.g. 90 or 180"),
    ("zero-seeds", {"--seeds": "0"}, [], 2, "argument --seeds: expected a positive integer, got '0'"),
    ("word-seeds", {"--seeds": "two"}, [], 2, "argument --seeds: expected a positive integer, got 'two'"),
    ("missing-data", {"--data": "nowhere"}, [], 1, "--data: folder not found: nowhere"),
    ("data-without-sequences", {"--data": "."}, [], 1, "no 'sequences' folder in ."),
    ("missing-row-file", {"--rows": "mine"}, ["--row", "mine=absent.yaml"], 1,
     "--row mine=absent.yaml: file not found"),
    ("unknown-row-field", {"--rows": "mine"}, ["--row", "mine=unknown.yaml"], 1,
     "--row mine=unknown.yaml: unknown field(s) optim.speed; optim has batch_size"),
    ("row-sets-the-seed", {"--rows": "mine"}, ["--row", "mine=seeded.yaml"], 1,
     "--row mine=seeded.yaml: sets seed, which the command sets for every run"),
    ("row-named-as-built-in", {}, ["--row", "full=unknown.yaml"], 1,
     "--row full=unknown.yaml: 'full' is a built-in row; give yours another name"),
    ("row-not-selected", {}, ["--row", "mine=good.yaml"], 1, "--row mine=...: defined but not selected"),
    ("row-without-name", {}, ["--row", "seeded.yaml"], 1, "--row must look like NAME=PATH.yaml, got 'seeded.yaml'"),
    ("missing-config", {}, ["--config", "absent.yaml"], 1, "configuration file not found: absent.yaml"),
    ("out-is-a-file", {"--out": "unknown.yaml"}, [], 1, "--out unknown.yaml: exists and is not a folder"),
]


@pytest.fixture
def folder(tmp_path, monkeypatch, ablation_data):
    (tmp_path / "unknown.yaml").write_text("optim: {speed: 3}\n")
    (tmp_path / "seeded.yaml").write_text("seed: 4\n")
    (tmp_path / "good.yaml").write_text("optim: {learning_rate: 1.0e-5}\n")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def files_in(folder: Path) -> dict:
    return {str(path.relative_to(folder)): path.read_bytes() for path in sorted(folder.rglob("*")) if path.is_file()}


@pytest.mark.parametrize("case, changes, extra, status, message", CASES, ids=[case[0] for case in CASES])
def test_a_bad_input_is_refused_in_one_line_and_writes_nothing(case, changes, extra, status, message, folder,
                                                                ablation_data, capsys):
    options = {**GOOD, **changes}
    argv = ["ablate"]
    for option, value in options.items():
        if value is not None:
            argv += [option, value.format(data=ablation_data)]
    before = files_in(folder)
    try:
        code = cli.main(argv + extra)
    except SystemExit as exit:  # refused by argparse
        code = exit.code
    err = capsys.readouterr().err
    assert code == status, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("asanet ablate: error: ") and message in last, err
    assert "Traceback" not in err
    assert files_in(folder) == before and not (folder / "out").exists()


def test_another_configuration_in_out_is_refused(ablation_data, tiny_base, tmp_path, capsys):
    """A run folder of another budget is not mixed into the table (no training: a config.yaml stands for the run)."""
    out = tmp_path / "out"
    run = out / "runs" / "full" / "seed_0"
    run.mkdir(parents=True)
    argv = ["ablate", "--data", str(ablation_data), "--rows", "full", "--seeds", "1", "--out", str(out),
            "--config", str(tiny_base)]
    options = AblationOptions(data=ablation_data, rows=("full",), budget=Budget(steps=3), seeds=1, out=out,
                              config=str(tiny_base))
    (run / "config.yaml").write_text(yaml.safe_dump(config_to_dict(plan_ablation(options).runs[0].config)))
    assert cli.main(argv + ["--steps", "3", "--report-only"]) == 0  # the same configuration: accepted
    capsys.readouterr()
    assert cli.main(argv + ["--steps", "6"]) == 1
    err = capsys.readouterr().err
    assert f"{run} holds a run of row full seed 0 with another configuration (schedule.max_steps_per_epoch 1 -> 2)" \
        in err and "remove that folder or give another --out" in err


def test_an_unreadable_run_record_is_named(ablation_data, tiny_base, tmp_path, capsys):
    out = tmp_path / "out"
    run = out / "runs" / "full" / "seed_0"
    run.mkdir(parents=True)
    (run / "result.json").write_text('{"config": ')  # cut short
    argv = ["ablate", "--data", str(ablation_data), "--rows", "full", "--steps", "3", "--seeds", "1", "--out",
            str(out), "--config", str(tiny_base)]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert f"{run / 'result.json'}: not a readable run record" in err and f"remove {run} to train" in err
