"""``asanet ablate`` end to end on a tiny budget: two rows, one seed, three steps. Interrupted in the
second run, it keeps the first; called again it trains only what is left, from the checkpoint;
called a third time it trains nothing."""

import json
import math

import cv2

from asanet import cli
from asanet.networks.system import DepthMotionSystem
from asanet.train import Trainer


def mtimes(folder):
    return {str(path.relative_to(folder)): path.stat().st_mtime_ns for path in sorted(folder.rglob("*"))}


def logged_steps(run_folder):
    records = [json.loads(line) for line in (run_folder / "log.jsonl").read_text().splitlines()]
    return [record["step"] for record in records if record["event"] == "step"]


def interrupt_the_asanet_run_at_its_second_step(monkeypatch):
    original = Trainer.train_step

    def train_step(self, model, batch, phase):
        if self.config.model.pose_network == "asanet" and self.step == 1:
            raise KeyboardInterrupt
        return original(self, model, batch, phase)

    monkeypatch.setattr(Trainer, "train_step", train_step)


def parameters(pose_network):
    return sum(p.numel() for p in DepthMotionSystem(18, pose_network).parameters())


def check_results(out, ablation_data, capsys):
    summary = json.loads((out / "ablation.json").read_text())
    assert summary["runs_finished"] == summary["runs_planned"] == 2 and summary["held_out"] == ["02"]
    monodepth2, full = summary["rows"]
    assert (monodepth2["name"], full["name"]) == ("monodepth2", "full")
    assert [key for key, _, _ in monodepth2["changes"]] == [
        "model.pose_network", "objective.geometric_weight", "schedule.auto_mask_phases",
        "schedule.auto_mask_warmup_steps", "schedule.epochs_per_phase", "schedule.phases"]
    assert full["changes"] == []
    for row, pose_network in ((monodepth2, "resnet"), (full, "asanet")):
        (run,) = row["runs"]
        assert run["seed"] == 0 and run["steps"] == 3 and run["snippets"] == 6
        assert [entry["step"] for entry in run["curve"]] == [0, 1, 2, 3]  # untrained, then each epoch
        metrics = run["metrics"]
        for key in ("abs_rel_all", "abs_rel_static", "abs_rel_moving", "sq_rel_all", "rmse_moving", "a1_static",
                    "cosine_prev", "cosine_next", "ate"):
            assert math.isfinite(metrics[key]), key
        assert "t_err" in metrics and "r_err" in metrics  # None here: 8 frames are shorter than any KITTI segment
        assert metrics["parameters"] == parameters(pose_network)
        assert run["seconds_per_step"] > 0 and run["wall_s"] >= run["train_s"]
        assert row["summary"]["abs_rel_all"]["mean"] == metrics["abs_rel_all"]
    assert monodepth2["runs"][0]["metrics"]["dynamic_iou"] is None  # no motion field: NaN, as JSON null
    assert 0 <= full["runs"][0]["metrics"]["dynamic_iou"] <= 1
    # the numbers are the library's evaluation: asanet eval-depth on the same checkpoint agrees
    json_path = out.parent / "eval.json"
    assert cli.main(["eval-depth", "--checkpoint", str(out / "runs" / "full" / "seed_0"), "--data",
                     str(ablation_data), "--sequences", "02", "--json", str(json_path)]) == 0
    capsys.readouterr()
    evaluated = json.loads(json_path.read_text())
    assert evaluated["moving"]["median_scaled"]["abs_rel"] == full["runs"][0]["metrics"]["abs_rel_moving"]
    assert evaluated["dynamic"]["iou"] == full["runs"][0]["metrics"]["dynamic_iou"]

    report = (out / "ablation.md").read_text()
    assert "All 2 runs finished." in report and "Budget: 3 steps per run. Training seed 0;" in report
    assert "| metric | `monodepth2` | `full` |" in report and "| AbsRel, moving-object pixels |" in report
    assert "| `full` against `monodepth2` |" in report and "](ablation.png)" in report
    assert "Command: `asanet ablate --data " in report and "--rows monodepth2,full --steps 3 --seeds 1" in report
    image = cv2.imread(str(out / "ablation.png"))
    assert image is not None and image.shape[1] == 1280


def test_ablate_end_to_end(ablation_data, tiny_base, tmp_path, capsys, monkeypatch):
    out = tmp_path / "ablation"
    argv = ["ablate", "--data", str(ablation_data), "--rows", "monodepth2,full", "--steps", "3", "--seeds", "1",
            "--out", str(out), "--config", str(tiny_base), "--quiet"]
    monodepth2, full = out / "runs" / "monodepth2" / "seed_0", out / "runs" / "full" / "seed_0"

    # 1. Ctrl-C in the second run's second step: the first run counts, the second does not
    with monkeypatch.context() as patch:
        interrupt_the_asanet_run_at_its_second_step(patch)
        assert cli.main(argv) == 130
    err = capsys.readouterr().err
    assert "[ablate] row 1/2 monodepth2, seed 1/1 (seed 0): training: 3 epochs of 1 step (phase 1: 3 epochs), " \
           "auto-mask in phase 1 from step 2" in err
    assert "asanet ablate: interrupted; the finished runs are kept" in err
    summary = json.loads((out / "ablation.json").read_text())
    assert summary["runs_finished"] == 1 and [len(row["runs"]) for row in summary["rows"]] == [1, 0]
    assert "1 of 2 runs finished" in (out / "ablation.md").read_text()
    assert (monodepth2 / "result.json").is_file() and not (full / "result.json").exists()
    assert logged_steps(full) == [1] and (full / "checkpoints" / "last.pt").is_file()

    # 2. again: the finished run is not touched, the interrupted one continues from its checkpoint
    finished = mtimes(monodepth2)
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert f"row 1/2 monodepth2, seed 1/1 (seed 0): finished already ({monodepth2}), not trained again" in err
    assert f"row 2/2 full, seed 1/1 (seed 0): continuing from {full / 'checkpoints' / 'last.pt'}" in err
    assert mtimes(monodepth2) == finished
    assert logged_steps(full) == [1, 2, 3]  # each step trained once
    check_results(out, ablation_data, capsys)

    # 3. once more: nothing is trained, only the report is written again
    runs = mtimes(out / "runs")
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert err.count("not trained again") == 2 and "training:" not in err and "continuing" not in err
    assert mtimes(out / "runs") == runs

    # 4. the report alone, from what is finished
    (out / "ablation.md").unlink()
    assert cli.main([*argv, "--report-only"]) == 0
    assert "training nothing" in capsys.readouterr().err
    assert "All 2 runs finished." in (out / "ablation.md").read_text() and mtimes(out / "runs") == runs
