"""The ablation's report: ``ablation.json`` (everything), ``ablation.md`` (the table, each row
against the one before it, the runs) and ``ablation.png`` (the learning curves).

Every metric is shown as the mean over the finished seeds and, with two or more, its range
(min-max). The table's rows are :data:`METRICS` that some run has, then any other metric the
evaluation gave that is not in :data:`NOT_TABULATED` (so a metric the evaluation gains appears
under its own name).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .._atomic import write_json_atomic, write_text_atomic
from .picture import Curve, draw_learning_curves

#: The table's metrics, in order: key, label, digits, scale, and whether lower is better (None: neither).
METRICS = (
    ("abs_rel_all", "AbsRel, all pixels", 3, 1, True),
    ("abs_rel_static", "AbsRel, static pixels", 3, 1, True),
    ("abs_rel_moving", "AbsRel, moving-object pixels", 3, 1, True),
    ("sq_rel_all", "Sq Rel, all pixels", 3, 1, True),
    ("sq_rel_static", "Sq Rel, static pixels", 3, 1, True),
    ("sq_rel_moving", "Sq Rel, moving-object pixels", 3, 1, True),
    ("rmse_all", "RMSE (m), all pixels", 3, 1, True),
    ("rmse_static", "RMSE (m), static pixels", 3, 1, True),
    ("rmse_moving", "RMSE (m), moving-object pixels", 3, 1, True),
    ("a1_all", "δ < 1.25, all pixels", 3, 1, False),
    ("a1_static", "δ < 1.25, static pixels", 3, 1, False),
    ("a1_moving", "δ < 1.25, moving-object pixels", 3, 1, False),
    ("t_err", "t_err (%, 7-DoF aligned)", 2, 1, True),
    ("r_err", "r_err (°/100 m)", 2, 1, True),
    ("ate", "ATE (m, 7-DoF aligned)", 3, 1, True),
    ("cosine_prev", "translation direction cosine, previous frame", 3, 1, False),
    ("cosine_next", "translation direction cosine, next frame", 3, 1, False),
    ("dynamic_precision", "M_dynamic precision vs true movers", 3, 1, False),
    ("dynamic_recall", "M_dynamic recall", 3, 1, False),
    ("dynamic_iou", "M_dynamic IoU", 3, 1, False),
    ("attention_precision", "ASA attention (dynamic path) precision vs true movers", 3, 1, False),
    ("attention_recall", "ASA attention recall", 3, 1, False),
    ("attention_iou", "ASA attention IoU", 3, 1, False),
    ("dynamic_selected_share", "share of pixels auto-selecting gives the motion field", 3, 1, None),
    ("parameters", "parameters (millions)", 2, 1e-6, None),
    ("seconds_per_step", "training seconds per step", 3, 1, True),
    ("wall_s", "wall time per run (min: training, validations, evaluation)", 1, 1 / 60, True),
)

#: Metrics kept in ``ablation.json`` only (the table's other rows come from the evaluation as it is).
NOT_TABULATED = {
    *(f"{name}_{region}" for name in ("rmse_log", "a2", "a3") for region in ("all", "static", "moving")),
    "abs_rel_unscaled_all", "cosine_prev_min", "cosine_next_min", "ate_5frame", "rpe_trans", "rpe_rot",
    "parameters_depth", "parameters_motion", "steps", "train_s", "train_wall_s", "evaluation_s",
}

#: What "each row against the one before it" compares: key, label, lower is better.
COMPARED = (("abs_rel_moving", "AbsRel, moving-object pixels", True), ("dynamic_iou", "M_dynamic IoU", False),
            ("abs_rel_all", "AbsRel, all pixels", True))

#: The learning curves' panels: the validation key, the title, the y axis label, the lowest y.
PANELS = (("abs_rel_static", "held-out AbsRel, static pixels", "AbsRel (median-scaled)", None),
          ("dynamic_iou", "held-out M_dynamic IoU vs true movers", "IoU", 0.0))


def format_cell(entry: dict | None, digits: int = 3, scale: float = 1.0) -> str:
    """``"0.289"`` (one seed), ``"0.289 (0.281–0.297)"`` (mean and range of several), ``"n/a"`` (none)."""
    if not entry or entry.get("mean") is None:
        return "n/a"
    mean = f"{entry['mean'] * scale:.{digits}f}"
    if entry["n"] < 2:
        return mean
    return f"{mean} ({entry['min'] * scale:.{digits}f}–{entry['max'] * scale:.{digits}f})"


def table_keys(rows: list) -> list[tuple]:
    """The table's metric rows: :data:`METRICS` some row has, then the other metrics found, sorted."""
    present = {key for row in rows for key in row["summary"]}
    known = [metric for metric in METRICS if metric[0] in present]
    named = {metric[0] for metric in METRICS} | NOT_TABULATED
    others = [(key, key, 3, 1, None) for key in sorted(present - named)]
    return known + others


def metrics_table(rows: list) -> str:
    """The Markdown table: a line per metric, a column per row of the ablation."""
    lines = ["| metric | " + " | ".join(f"`{row['name']}`" for row in rows) + " |",
             "|---|" + "---|" * len(rows)]
    for key, label, digits, scale, _ in table_keys(rows):
        cells = [format_cell(row["summary"].get(key), digits, scale) for row in rows]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def compare(before: dict | None, after: dict | None, lower_is_better: bool, digits: int = 3) -> str:
    """How ``after`` stands against ``before`` (two :func:`~asanet.ablation.run.spread` entries).

    "better/worse beyond the spread" when the seeds' ranges do not overlap; "within the spread"
    when they do; with one seed of either side there is no spread to judge by, which it says.
    """
    if not before or not after or before.get("mean") is None or after.get("mean") is None:
        return "n/a"
    difference = after["mean"] - before["mean"]
    better = difference < 0 if lower_is_better else difference > 0
    text = f"{before['mean']:.{digits}f} → {after['mean']:.{digits}f} ({difference:+.{digits}f})"
    if abs(difference) < 0.5 * 10.0 ** -digits:
        return text + ", the same at this precision"
    direction = "better" if better else "worse"
    if min(before["n"], after["n"]) < 2:
        return f"{text}, {direction}; one seed, no spread to judge by"
    separated = (after["max"] < before["min"]) if (difference < 0) else (after["min"] > before["max"])
    return f"{text}, {direction}" + (" beyond the spread over seeds" if separated else ", within the spread over seeds")


def comparison_table(rows: list) -> str:
    lines = ["| row against the one before | " + " | ".join(label for _, label, _ in COMPARED) + " |",
             "|---|" + "---|" * len(COMPARED)]
    for before, after in zip(rows, rows[1:]):
        cells = [compare(before["summary"].get(key), after["summary"].get(key), lower) for key, _, lower in COMPARED]
        lines.append(f"| `{after['name']}` against `{before['name']}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _change_text(changes: list) -> str:
    return "; ".join(f"`{key}` {old!r} → {new!r}" for key, old, new in changes) or "none (the base)"


def runs_table(rows: list) -> str:
    lines = ["| row | seed | steps | training s/step | training min | evaluation s | folder |",
             "|---|---|---|---|---|---|---|"]
    for row in rows:
        for run in row["runs"]:
            lines.append(f"| `{row['name']}` | {run['seed']} | {run['steps']} | {run['seconds_per_step']:.3f} | "
                         f"{run['train_wall_s'] / 60:.1f} | {run['evaluation_s']:.0f} | `{run['folder']}` |")
    return "\n".join(lines)


def result_line(result: dict) -> str:
    """One line of a finished run: depth, odometry, ``M_dynamic``, steps and time."""
    metrics = result["metrics"]

    def value(key: str, digits: int = 3) -> str:
        number = metrics.get(key)
        return f"{number:.{digits}f}" if number is not None and math.isfinite(number) else "n/a"

    return (f"AbsRel {value('abs_rel_all')} (static {value('abs_rel_static')}, moving {value('abs_rel_moving')}), "
            f"t_err {value('t_err', 2)} %, M_dynamic IoU {value('dynamic_iou')}; {result['steps']} steps, "
            f"{result['seconds_per_step']:.3f} s/step, {result['wall_s'] / 60:.1f} min")


def aggregate_curve(runs: list, key: str) -> Curve | None:
    """The mean and range over the runs' ``key`` at each validation (the k-th of every run), or None.

    Validations where no run has a finite value are left out; x is the mean step of the k-th validations.
    """
    curves = [run.get("curve", []) for run in runs]
    points = []
    for index in range(max((len(curve) for curve in curves), default=0)):
        entries = [curve[index] for curve in curves if index < len(curve)]
        values = [float(e[key]) for e in entries if e.get(key) is not None and math.isfinite(float(e[key]))]
        if values:
            step = float(np.mean([float(e.get("step") or 0) for e in entries]))
            points.append((step, float(np.mean(values)), min(values), max(values)))
    if not points:
        return None
    steps, mean, low, high = (np.array(column) for column in zip(*points))
    return Curve(steps, mean, low, high)


def draw_report_picture(path: Path, summary: dict) -> None:
    """``ablation.png``: the :data:`PANELS` of every row's finished runs."""
    rows = summary["rows"]
    panels = [{"title": title, "y_label": y_label, "lowest": lowest,
               "curves": [aggregate_curve(row["runs"], key) for row in rows]}
              for key, title, y_label, lowest in PANELS]
    seeds = summary["seeds"]
    title = (f"{summary['budget_text']} per run; line: mean over {seeds} seed{'s' if seeds > 1 else ''}, "
             "band: min-max over seeds; trainer's validations")
    draw_learning_curves(path, panels, [row["name"] for row in rows], title)


def _settings(summary: dict) -> list[str]:
    finished, planned = summary["runs_finished"], summary["runs_planned"]
    state = (f"All {planned} runs finished." if finished == planned
             else f"{finished} of {planned} runs finished (the table holds those only; the same command continues).")
    seeds = summary["seeds"]
    return [
        state,
        "",
        f"Data: `{summary['data']}`, evaluated on the held-out sequence{'s' if len(summary['held_out']) > 1 else ''} "
        f"{', '.join(summary['held_out'])} (every snippet). Base configuration: `{summary['base']}`. Budget: "
        f"{summary['budget_text']} per run. Training seed{f's 0 to {seeds - 1}' if seeds > 1 else ' 0'}; "
        f"{summary['threads']} thread{'s' if summary['threads'] != 1 else ''}.",
        "",
        f"Command: `{summary['command']}`" if summary["command"] else "",
    ]


def markdown(summary: dict) -> str:
    """The text of ``ablation.md``."""
    rows = summary["rows"]
    parts = ["# Ablation", "", *_settings(summary), "", "## Held-out metrics", "",
             "Mean over the finished seeds, (min–max) with two or more.", "", metrics_table(rows), "",
             "Depth median-scaled per image, 1e-3 to 80 m, averaged over images; odometry chained from the "
             "frame-to-frame ego-motion and aligned with a 7-DoF Sim(3), averaged over the held-out sequences; "
             "`M_dynamic` evaluated as the objective trains it (n/a for a row without a motion field); see "
             "docs/evaluation.md.", ""]
    if len(rows) > 1:
        parts += ["## Each row against the one before it", "", comparison_table(rows), ""]
    parts += ["## Learning curves", "", "![held-out AbsRel and M_dynamic IoU against training steps](ablation.png)",
              "", "The trainer's validation after every epoch (on the configuration's `data.val_max_snippets` "
              "held-out snippets; the first point is the untrained networks).", "", "## Rows", ""]
    for row in rows:
        parts.append(f"- `{row['name']}`: {row['description']}. {row['schedule']}. Changes from the base: "
                     f"{_change_text(row['changes'])}.")
    parts += ["", "## Runs", "", runs_table(rows), "",
              "Each run folder is the trainer's (`config.yaml`, `log.jsonl`, `metrics.json`, `checkpoints/last.pt`) "
              "with `result.json`, written last; `ablation.json` holds every number.", ""]
    return "\n".join(parts)


def write_reports(out: Path, summary: dict) -> dict:
    """Writes ``ablation.json``, ``ablation.md`` and ``ablation.png`` into ``out`` (atomically); returns the summary."""
    budget = summary["budget"]
    summary = dict(summary, budget_text=(f"{budget['steps']} steps" if budget["steps"] is not None
                                         else f"{budget['minutes']:g} minutes"))
    write_json_atomic(out / "ablation.json", summary)
    draw_report_picture(out / "ablation.png", summary)
    write_text_atomic(out / "ablation.md", markdown(summary))
    return summary
