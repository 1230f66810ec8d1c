"""``report.md`` of a demo run: the metrics of every model side by side, the pictures and the
learning curve of the training run."""

from __future__ import annotations

import json
import math
from pathlib import Path

from .._atomic import write_text_atomic

#: The report's rows: key in the metrics, label, unit, digits, and whether lower is better.
METRIC_ROWS = (
    ("abs_rel", "AbsRel, median-scaled, all pixels", "", 3, True),
    ("abs_rel_static", "AbsRel, static pixels", "", 3, True),
    ("abs_rel_moving", "AbsRel, moving-object pixels", "", 3, True),
    ("sq_rel", "Sq Rel", "", 3, True),
    ("rmse", "RMSE", " m", 3, True),
    ("rmse_log", "RMSE log", "", 3, True),
    ("a1", "δ < 1.25", "", 3, False),
    ("abs_rel_unscaled", "AbsRel, unscaled", "", 3, True),
    ("scale_ratio_std", "spread of the median-scaling ratios (std / median)", "", 3, True),
    ("cosine_prev", "translation direction cosine, previous frame", "", 3, False),
    ("cosine_next", "translation direction cosine, next frame", "", 3, False),
    ("t_err", "t_err (KITTI segments, 7-DoF aligned)", " %", 2, True),
    ("r_err", "r_err", " deg/100 m", 2, True),
    ("ate", "ATE (7-DoF aligned)", " m", 3, True),
    ("ate_5frame", "ATE over 5-frame snippets (Monodepth2)", " m", 4, True),
    ("movers_share", "true movers' share of the pixels", "", 3, False),
    ("dynamic_share", "M_dynamic (as trained): share of the pixels it selects", "", 3, False),
    ("dynamic_precision", "M_dynamic precision vs true movers", "", 3, False),
    ("dynamic_recall", "M_dynamic recall", "", 3, False),
    ("dynamic_iou", "M_dynamic IoU", "", 3, False),
    ("attention_share", "ASA attention (1 - M_S > 1/2): share of the pixels", "", 3, False),
    ("attention_precision", "ASA attention precision vs true movers", "", 3, False),
    ("attention_recall", "ASA attention recall", "", 3, False),
    ("attention_iou", "ASA attention IoU", "", 3, False),
)

COLUMNS = (("untrained", "untrained"), ("asanet", "ASANet, trained"), ("baseline", "baseline, trained"))


def format_value(value, unit: str = "", digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}f}{unit}"


def metrics_table(metrics: dict) -> str:
    """The Markdown table of every model's metrics (columns for the models present)."""
    columns = [(name, label) for name, label in COLUMNS if name in metrics]
    lines = ["| metric | " + " | ".join(label for _, label in columns) + " |",
             "|---|" + "---|" * len(columns)]
    for key, label, unit, digits, _ in METRIC_ROWS:
        cells = [format_value(metrics[name].get(key), unit, digits) for name, _ in columns]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def learning_curve(run_folder: Path) -> str:
    """The validations of a training run as a Markdown table (empty without ``metrics.json``)."""
    path = run_folder / "metrics.json"
    if not path.is_file():
        return ""
    validations = json.loads(path.read_text()).get("validations", [])
    lines = ["| min | phase | step | AbsRel static | AbsRel moving | cos prev | cos next | IoU M_dynamic "
             "| share M_dynamic | IoU attention |", "|---|---|---|---|---|---|---|---|---|---|"]
    for entry in validations:
        minutes = entry.get("elapsed_s", math.nan) / 60
        cells = [format_value(minutes, digits=1), str(entry.get("phase")), str(entry.get("step"))]
        keys = ("abs_rel_static", "abs_rel_moving", "cosine_prev", "cosine_next", "dynamic_iou", "dynamic_share",
                "attention_iou")
        cells += [format_value(entry.get(key)) for key in keys]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def demo_headline(summary: dict) -> str:
    """One sentence on what the demo's training did, from :func:`~asanet.demo.run.run_demo`'s summary."""
    before, after = summary["metrics"]["untrained"], summary["metrics"]["asanet"]
    reduction = summary["criteria"]["abs_rel_reduction"]
    return (
        f"After {summary['training']['asanet']['steps']} training steps "
        f"({summary['training']['asanet']['wall_s'] / 60:.1f} min), held-out AbsRel went from "
        f"{format_value(before['abs_rel'])} to {format_value(after['abs_rel'])} ({100 * reduction:.0f} % lower), "
        f"t_err from {format_value(before['t_err'], ' %', 2)} to {format_value(after['t_err'], ' %', 2)}, and "
        f"M_dynamic overlaps the true moving objects with IoU {format_value(after['dynamic_iou'])} "
        f"(precision {format_value(after.get('dynamic_precision'))}; it selects "
        f"{_percent(after.get('dynamic_share'))} of the pixels, the movers cover "
        f"{_percent(after.get('movers_share'))}), "
        f"the ASA attention with IoU {format_value(after.get('attention_iou'))} (it selects "
        f"{_percent(after.get('attention_share'))})."
    )


def _percent(share) -> str:
    return "n/a" if share is None or not math.isfinite(share) else f"{100 * share:.1f} %"


def write_report(path: Path, summary: dict) -> None:
    """Writes the report of :func:`~asanet.demo.run.run_demo`'s ``summary`` to ``path`` (atomically)."""
    folder = path.parent
    data = summary["data"]
    parts = [
        "# asanet demo",
        "",
        demo_headline(summary),
        "",
        f"Data: {data['sequences']} synthetic sequences of {data['frames']} frames at {data['size'][0]}x"
        f"{data['size'][1]} (seed {data['seed']}); trained on the first {data['sequences'] - 1}, evaluated on the "
        f"held-out sequence {data['held_out']} ({summary['metrics']['asanet']['snippets']} snippets). Budget per "
        f"training run: 9 epochs of {summary['steps_per_epoch'] or 'all'} steps"
        + (f", at most {summary['minutes']:g} min" if summary["minutes"] else "")
        + f"; {summary['threads']} thread{'s' if summary['threads'] != 1 else ''}; the whole demo took "
        f"{summary['wall_s'] / 60:.1f} min.",
        "",
        "## Metrics on the held-out sequence",
        "",
        metrics_table(summary["metrics"]),
        "",
        "Depth: median-scaled per image unless said otherwise, depth 1e-3 to 80 m, averaged over images "
        "(docs/evaluation.md). Odometry: frame-to-frame motions chained, then aligned with a 7-DoF Sim(3).",
        "",
        "## Pictures",
        "",
        "Each grid: the snippet's frames; depth of the untrained and trained networks and the truth (magma, "
        "near is bright); `M_auto`, `M_dynamic` (pixels whose loss the objective takes from the "
        "motion-field warp, as trained), the ASA attention's dynamic share `1 - M_S` of the finest block "
        "(bright: dynamic) and the true moving objects; the photometric error of the rigid warp, after "
        "auto-selecting, and what auto-selecting removed (the paper's Fig. 4).",
        "",
    ]
    parts += [f"![{Path(picture).stem}]({picture})" for picture in summary["pictures"]]
    for name, label in (("asanet", "ASANet"), ("baseline", "the baseline")):
        if name in summary["training"]:
            run = summary["training"][name]
            curve = learning_curve(Path(run["run"]))
            if curve:
                parts += ["", f"## Learning curve of {label} (`{run['run']}`)", "", curve]
    parts += ["", "Files: `metrics.json` (every number above, and the depth metrics by region), the training "
              "run folders (configuration, `log.jsonl`, `metrics.json`, `checkpoints/last.pt`).", ""]
    folder.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, "\n".join(parts))


__all__ = ["METRIC_ROWS", "demo_headline", "learning_curve", "metrics_table", "write_report"]
