"""What one finished run of an ablation measured: the held-out evaluation, the learning curve,
the parameters and the time.

The evaluation is the library's own (docs/evaluation.md): :func:`asanet.train.validation.validate`
over every snippet of the held-out sequences (depth on all, static and moving-object pixels,
translation direction, ``M_dynamic`` and whatever else that summary holds) and
:func:`asanet.eval.evaluate_odometry` on each held-out sequence. Every real-valued entry of the
validation summary is kept under its own name, so a key the evaluation gains appears in the
ablation's files without a change here.
"""

from __future__ import annotations

import json
import math
import numbers
import time
from pathlib import Path

from ..data import KittiOdometryDataset
from ..eval import evaluate_odometry, load_model
from ..metrics import DEPTH_METRIC_NAMES
from ..train.validation import validate

#: Depth regions of the validation summary (``summary["depth"][region]``).
REGIONS = ("all", "static", "moving")

#: Odometry metrics kept from :func:`~asanet.eval.evaluate_odometry`, averaged over the held-out sequences.
ODOMETRY_KEYS = ("t_err", "r_err", "ate", "ate_5frame", "rpe_trans", "rpe_rot")

#: Summary entries that are not a metric of the networks (the validation loss depends on the row's objective).
NOT_METRICS = ("snippets", "loss", "step", "epoch", "phase", "elapsed_s", "validation_s")


def is_real(value) -> bool:
    """Whether ``value`` is a real number (not a bool)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def summary_metrics(summary: dict) -> dict:
    """The flat metrics of a :func:`~asanet.train.validation.validate` summary.

    Depth: ``{metric}_{region}`` (median-scaled, :data:`DEPTH_METRIC_NAMES` x :data:`REGIONS`) and
    ``abs_rel_unscaled_all``; then every other real-valued top-level entry under its own name
    (``cosine_prev``, ``dynamic_iou``, ...), except :data:`NOT_METRICS`.
    """
    metrics: dict = {}
    for region in REGIONS:
        result = summary["depth"][region]
        for name in DEPTH_METRIC_NAMES:
            metrics[f"{name}_{region}"] = float(result["median_scaled"][name])
    metrics["abs_rel_unscaled_all"] = float(summary["depth"]["all"]["unscaled"]["abs_rel"])
    for key, value in summary.items():
        if is_real(value) and key not in NOT_METRICS and key not in metrics:
            metrics[key] = float(value)
    return metrics


def evaluate_run(run_folder: Path, data: Path, sequences: list[str], device: str = "cpu") -> dict:
    """Evaluates the last checkpoint of ``run_folder`` on the held-out ``sequences`` of ``data``.

    Returns:
        ``{"metrics": flat dict (see :func:`summary_metrics`, plus :data:`ODOMETRY_KEYS` as the
        mean over the sequences and ``parameters``, ``parameters_depth``, ``parameters_motion``),
        "odometry": {sequence: its metrics}, "snippets": n, "evaluation_s": seconds}``.
    """
    started = time.perf_counter()
    model = load_model(run_folder, device)
    dataset = KittiOdometryDataset(data, sequences, size=model.size, stride=model.config.data.stride)
    summary = validate(model.system, model.config.objective, dataset, range(len(dataset)), model.device)
    metrics = summary_metrics(summary)
    odometry = {}
    for sequence in sequences:
        result = evaluate_odometry(model, data, sequence)["metrics"]
        odometry[sequence] = {key: float(result[key]) for key in ODOMETRY_KEYS}
    for key in ODOMETRY_KEYS:
        values = [entry[key] for entry in odometry.values() if math.isfinite(entry[key])]
        metrics[key] = sum(values) / len(values) if values else math.nan
    system = model.system
    metrics["parameters_depth"] = sum(p.numel() for p in system.depth_net.parameters())
    metrics["parameters_motion"] = sum(p.numel() for p in system.motion_net.parameters())
    metrics["parameters"] = metrics["parameters_depth"] + metrics["parameters_motion"]
    return {"metrics": metrics, "odometry": odometry, "snippets": len(dataset),
            "evaluation_s": time.perf_counter() - started}


def learning_curve(run_folder: Path) -> list[dict]:
    """The trainer's validations of a run (``metrics.json``): step, phase and every real-valued entry.

    The first entry is the untrained networks (step 0). Empty when the run validated nothing.
    """
    path = run_folder / "metrics.json"
    if not path.is_file():
        return []
    validations = json.loads(path.read_text(encoding="utf-8")).get("validations", [])
    return [{key: value for key, value in entry.items() if is_real(value) or value is None}
            for entry in validations]


def training_time(curve: list[dict], steps: int, measured_s: float) -> dict:
    """``train_s`` (training without the validations), ``seconds_per_step`` and ``train_wall_s``.

    Taken from the trainer's validations, whose ``elapsed_s`` counts from the run's start across
    resumes; ``measured_s`` (this call's time around training) when the run validated nothing.
    """
    timed = [entry for entry in curve if is_real(entry.get("elapsed_s"))]
    if timed:
        wall = float(timed[-1]["elapsed_s"])
        validating = sum(float(entry.get("validation_s") or 0.0) for entry in timed)
    else:
        wall, validating = measured_s, 0.0
    train = max(wall - validating, 0.0)
    return {"train_wall_s": wall, "train_s": train, "seconds_per_step": train / steps if steps else math.nan}
