"""The report from finished runs: cells with the seeds' range, the verdicts against the row before,
metrics the evaluation gains appearing by themselves, and the picture."""

import math

import cv2
import numpy as np
import pytest

from asanet.ablation.picture import COLOURS, nice_ticks
from asanet.ablation.report import compare, format_cell, markdown, table_keys, write_reports
from asanet.ablation.run import spread


def entry(*values):
    return spread([{"x": value} for value in values])["x"]


def test_cells_show_the_mean_and_the_range_over_seeds():
    assert format_cell(entry(0.25)) == "0.250"
    assert format_cell(entry(0.2, 0.3)) == "0.250 (0.200–0.300)"
    assert format_cell(entry(math.nan)) == "n/a" and format_cell(None) == "n/a"
    assert format_cell(entry(2e6, 4e6), digits=2, scale=1e-6) == "3.00 (2.00–4.00)"
    assert entry(0.1, math.nan, 0.3)["n"] == 2  # a seed without the value does not count


@pytest.mark.parametrize("before, after, lower, verdict", [
    ((0.30, 0.32), (0.20, 0.22), True, "better beyond the spread over seeds"),
    ((0.30, 0.32), (0.31, 0.33), True, "worse, within the spread over seeds"),
    ((0.30, 0.32), (0.40, 0.42), True, "worse beyond the spread over seeds"),
    ((0.01, 0.02), (0.05, 0.06), False, "better beyond the spread over seeds"),
    ((0.30,), (0.20,), True, "better; one seed, no spread to judge by"),
    ((0.30, 0.30), (0.30, 0.30), True, "the same at this precision"),
])
def test_each_row_against_the_one_before(before, after, lower, verdict):
    assert compare(entry(*before), entry(*after), lower).endswith(verdict)


def test_no_value_on_either_side_is_not_a_verdict():
    assert compare(entry(math.nan), entry(0.1), False) == "n/a"


def test_nice_ticks():
    assert nice_ticks(0, 720) == [0, 200, 400, 600]
    assert nice_ticks(0.15, 0.52) == pytest.approx([0.2, 0.3, 0.4, 0.5])
    assert nice_ticks(0.0, 0.0)  # a flat curve still gets ticks


def fake_run(seed, abs_rel, iou, extra=None):
    curve = [{"step": step, "abs_rel_static": abs_rel + 0.3 * (1 - step / 90), "dynamic_iou": iou * step / 90}
             for step in (0, 30, 60, 90)]
    metrics = {"abs_rel_all": abs_rel, "abs_rel_moving": abs_rel / 2, "dynamic_iou": iou, "t_err": 5.0,
               "parameters": 3e7, **(extra or {})}
    return {"seed": seed, "steps": 90, "seconds_per_step": 0.5, "train_s": 45.0, "train_wall_s": 50.0,
            "evaluation_s": 5.0, "wall_s": 55.0, "metrics": metrics, "curve": curve,
            "folder": f"runs/row/seed_{seed}"}


def fake_summary(rows):
    summary_rows = []
    for name, runs in rows:
        numbers = [dict(run["metrics"], seconds_per_step=run["seconds_per_step"], wall_s=run["wall_s"])
                   for run in runs]
        summary_rows.append({"name": name, "description": f"row {name}", "source": "built-in",
                             "schedule": "3 epochs of 30 steps", "changes": [["model.pose_network", "a", "b"]],
                             "runs": runs, "summary": spread(numbers)})
    return {"command": "asanet ablate ...", "data": "data", "held_out": ["02"], "base": "small",
            "budget": {"steps": 90, "minutes": None}, "seeds": 2, "runs_planned": 4,
            "runs_finished": sum(len(runs) for _, runs in rows), "threads": 2, "rows": summary_rows}


def test_metrics_the_evaluation_gains_appear_under_their_names(tmp_path):
    new = {"attention_iou": 0.4, "some_new_score": 0.7}
    summary = fake_summary([("a", [fake_run(0, 0.3, math.nan), fake_run(1, 0.32, math.nan)]),
                            ("b", [fake_run(0, 0.2, 0.05, new), fake_run(1, 0.22, 0.06, new)])])
    labels = [label for _, label, *_ in table_keys(summary["rows"])]
    assert "ASA attention IoU" in labels and "some_new_score" in labels
    assert "ASA attention recall" not in labels  # shown only where some run has it
    text = markdown(dict(summary, budget_text="90 steps"))
    assert "| ASA attention IoU | n/a | 0.400 (0.400–0.400) |" in text
    assert "| some_new_score | n/a | 0.700 (0.700–0.700) |" in text
    assert "| M_dynamic IoU | n/a | 0.055 (0.050–0.060) |" in text
    assert "| `b` against `a` | 0.155 → 0.105 (-0.050), better beyond the spread over seeds |" in text


def test_the_files_and_the_picture(tmp_path):
    summary = fake_summary([("a", [fake_run(0, 0.3, math.nan), fake_run(1, 0.35, math.nan)]),
                            ("b", [fake_run(0, 0.2, 0.05), fake_run(1, 0.22, 0.06)])])
    written = write_reports(tmp_path, summary)
    assert written["budget_text"] == "90 steps"
    assert {p.name for p in tmp_path.iterdir()} == {"ablation.json", "ablation.md", "ablation.png"}
    image = cv2.imread(str(tmp_path / "ablation.png"))
    assert image.shape[1] == 1280 and image.shape[0] > 400
    for row in (0, 1):  # each row's line colour is drawn, and its shaded band (between white and the colour)
        colour = np.array(COLOURS[row])
        assert (np.abs(image.astype(int) - colour).sum(axis=2) < 30).sum() > 200
    left_panel = image[:, :640]
    assert (np.abs(left_panel.astype(int) - np.array(COLOURS[0])).sum(axis=2) < 30).sum() > 200
    right_panel = image[:, 640:]  # row a has no M_dynamic: only row b's colour there
    assert (np.abs(right_panel.astype(int) - np.array(COLOURS[0])).sum(axis=2) < 30).sum() < 100
    assert (np.abs(right_panel.astype(int) - np.array(COLOURS[1])).sum(axis=2) < 30).sum() > 200
