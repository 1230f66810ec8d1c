"""The ablation loop: every row trained with every seed on the same data and budget, then evaluated.

:func:`plan_ablation` checks every input and resolves every run's configuration before anything
is written; :func:`run_ablation` trains and evaluates the runs in order, one folder per row and
seed (``OUT/runs/<row>/seed_<i>``: the trainer's run folder, with ``result.json`` written last
and atomically), and rewrites the report after each run. A run whose ``result.json`` is there is
finished and is not trained again; a run stopped before it (Ctrl-C, a crash) continues from its
last checkpoint (epoch ends), or starts again when it has none, and counts only once finished.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import torch
import yaml

from .._atomic import write_json_atomic
from ..data import KittiOdometryDataset
from ..networks.system import resolve_precision
from ..train import Trainer
from ..train.checkpoint import latest_checkpoint
from ..train.config import TrainConfig, config_from_dict, config_to_dict, load_config
from ..train.data import held_out_split
from .measure import evaluate_run, learning_curve, training_time
from .report import result_line, write_reports
from .rows import (
    BUILTIN_ROWS,
    Budget,
    Row,
    config_differences,
    describe_schedule,
    merge,
    read_row_file,
    row_values,
    select_rows,
    steps_multiple_error,
)

#: The base configuration when ``--config`` is not given.
DEFAULT_BASE = "small"

#: The file that marks a run finished (written last, atomically).
RESULT_FILE = "result.json"


@dataclass(frozen=True)
class AblationOptions:
    """What ``asanet ablate`` was asked for.

    Attributes:
        data: folder in the KITTI odometry layout (``asanet synth``); its held-out sequences
            (``data.val_sequences`` of the base, by default the last one) are evaluated.
        rows: the rows to train, in order (built-in names or the names of ``row_files``).
        budget: the steps or minutes of every run.
        seeds: train each row with the seeds ``0 .. seeds - 1``.
        out: the ablation's folder.
        config: the base: a preset name or a YAML/JSON file (None: ``small``).
        row_files: ``(name, path)`` of the user's rows.
        progress: show the trainer's progress bars.
        report_only: write the report from the finished runs, train nothing.
        command: the command line, for the report.
    """

    data: Path
    rows: tuple
    budget: Budget
    seeds: int
    out: Path
    config: Optional[str] = None
    row_files: tuple = ()
    progress: bool = True
    report_only: bool = False
    command: str = ""


@dataclass
class PlannedRun:
    """One row trained with one seed: its configuration and folder."""

    row: Row
    row_number: int
    seed: int
    folder: Path
    config: TrainConfig
    schedule: str

    @property
    def finished(self) -> bool:
        return (self.folder / RESULT_FILE).is_file()


@dataclass
class Plan:
    """Every run of an ablation, checked and resolved (see :func:`plan_ablation`)."""

    options: AblationOptions
    base: dict
    rows: list
    runs: list
    held_out: list
    row_values: dict
    reference: dict  # the base with the budget (the ``full`` row): each row's changes are listed against it


def say(message: str) -> None:
    print(f"[ablate] {message}", file=sys.stderr, flush=True)


def steps_per_pass(values: dict) -> int:
    """The optimiser steps of one pass over a configuration's training snippets."""
    config = config_from_dict(values)
    training, _ = held_out_split(config.data)
    snippets = len(KittiOdometryDataset(config.data.root, training, size=config.data.size, stride=config.data.stride))
    if snippets == 0:
        raise ValueError(f"--data {config.data.root}: the training sequences {training} hold no snippets")
    return math.ceil(snippets / config.optim.batch_size)


def run_identity(config_dict: dict) -> dict:
    """What a finished run must share with the run planned now to count as it: the whole
    configuration but the logging and the data loader's workers, with the data folder resolved
    and ``model.precision`` as it runs on the run's device."""
    identity = {key: value for key, value in config_dict.items() if key != "logging"}
    identity["data"] = {key: value for key, value in config_dict["data"].items() if key != "workers"}
    identity["data"]["root"] = str(Path(config_dict["data"]["root"]).resolve())
    precision = resolve_precision(config_dict["model"]["precision"], torch.device(config_dict["device"]))
    identity["model"] = dict(config_dict["model"], precision=precision)
    return identity


def _check_folder_holds_this_run(run: PlannedRun) -> None:
    """Refuses a run folder that holds a run of another configuration (finished or not)."""
    for name in (RESULT_FILE, "config.yaml"):
        path = run.folder / name
        if not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
            saved = json.loads(text)["config"] if name == RESULT_FILE else yaml.safe_load(text)
            # Fields the saved configuration lacks (added since that run) take their defaults,
            # which keep the behaviour from before they existed.
            saved_identity = run_identity(config_to_dict(config_from_dict(saved)))
        except (ValueError, KeyError, TypeError, yaml.YAMLError) as error:
            raise ValueError(f"{path}: not a readable run record ({type(error).__name__}: {error}); remove "
                             f"{run.folder} to train that run again") from error
        differences = config_differences(saved_identity, run_identity(config_to_dict(run.config)))
        if differences:
            listed = "; ".join(f"{key} {old!r} -> {new!r}" for key, old, new in differences[:4])
            more = f" and {len(differences) - 4} more" if len(differences) > 4 else ""
            raise ValueError(f"{run.folder} holds a run of row {run.row.name} seed {run.seed} with another "
                             f"configuration ({listed}{more}); remove that folder or give another --out")
        return


def _user_rows(options: AblationOptions, base: dict) -> dict:
    rows: dict = {}
    for name, path in options.row_files:
        if name in rows:
            raise ValueError(f"--row {name}=...: given twice")
        rows[name] = read_row_file(name, Path(path), base)
    return rows


def plan_ablation(options: AblationOptions) -> Plan:
    """Checks every input and resolves every run; writes nothing.

    Raises:
        FileNotFoundError / ValueError: a missing data folder or row file, an unknown row or
            field, a budget the rows cannot split, a seed count below 1, an ``--out`` that is a
            file or holds runs of another configuration.
    """
    if isinstance(options.seeds, bool) or not isinstance(options.seeds, int) or options.seeds < 1:
        raise ValueError(f"--seeds must be a whole number >= 1, got {options.seeds!r}")
    if not options.data.is_dir():
        raise FileNotFoundError(f"--data: folder not found: {options.data}")
    if options.out.exists() and not options.out.is_dir():
        raise ValueError(f"--out {options.out}: exists and is not a folder")
    base = config_to_dict(load_config(options.config or DEFAULT_BASE, {"data": {"root": str(options.data)}}))
    _, held_out = held_out_split(config_from_dict(base).data)
    if not held_out:
        raise ValueError(f"--data {options.data}: needs a held-out sequence (at least 2 sequences, or "
                         "data.val_sequences in --config)")
    rows = select_rows(list(options.rows), _user_rows(options, base))
    check_steps_budget(rows, base, options.budget)
    values = {row.name: row_values(row, base, options.budget, steps_per_pass) for row in rows}
    runs = []
    for number, row in enumerate(rows, start=1):
        for seed in range(options.seeds):
            folder = options.out / "runs" / row.name / f"seed_{seed}"
            run_values = dict(values[row.name], seed=seed)
            run_values["logging"] = dict(run_values["logging"], out=str(folder), progress=options.progress)
            run = PlannedRun(row, number, seed, folder, config_from_dict(run_values), describe_schedule(run_values))
            _check_folder_holds_this_run(run)
            runs.append(run)
    try:
        reference = row_values(BUILTIN_ROWS["full"], base, options.budget, steps_per_pass)
    except ValueError:  # a budget the base's own epochs cannot split (rows with other epochs): the plain base
        reference = base
    return Plan(options, base, rows, runs, held_out, values, reference)


def check_steps_budget(rows: list, base: dict, budget: Budget) -> None:
    """Raises one ``ValueError`` naming every row that a ``--steps`` budget cannot split into equal epochs."""
    if budget.steps is None:
        return
    counts = {row.name: sum(merge(base, row.overlay(base))["schedule"]["epochs_per_phase"]) for row in rows}
    message = steps_multiple_error(budget.steps, counts)
    if message:
        raise ValueError(message)


def _header(plan: Plan, run: PlannedRun) -> str:
    return (f"row {run.row_number}/{len(plan.rows)} {run.row.name}, seed {run.seed + 1}/{plan.options.seeds} "
            f"(seed {run.seed})")


def train_and_evaluate(plan: Plan, run: PlannedRun) -> dict:
    """Trains one run (continuing its last checkpoint if it has one), evaluates it, writes ``result.json``."""
    header = _header(plan, run)
    resume = latest_checkpoint(run.folder)
    action = f"continuing from {resume}" if resume is not None else "training"
    say(f"{header}: {action}: {run.schedule}, into {run.folder}")
    started = time.perf_counter()
    trainer = Trainer(run.config, resume=resume)
    try:
        trainer.run()
    finally:
        trainer.wait_for_checkpoint()
    measured = time.perf_counter() - started
    curve = learning_curve(run.folder)
    timing = training_time(curve, trainer.step, measured)
    say(f"{header}: evaluating on the held-out sequence{'s' if len(plan.held_out) > 1 else ''} "
        f"{', '.join(plan.held_out)}")
    evaluation = evaluate_run(run.folder, plan.options.data, plan.held_out, run.config.device)
    result = {
        "row": run.row.name,
        "seed": run.seed,
        "config": yaml.safe_load((run.folder / "config.yaml").read_text(encoding="utf-8")),
        "steps": trainer.step,
        **timing,
        "evaluation_s": evaluation["evaluation_s"],
        "wall_s": timing["train_wall_s"] + evaluation["evaluation_s"],
        "snippets": evaluation["snippets"],
        "metrics": evaluation["metrics"],
        "odometry": evaluation["odometry"],
        "curve": curve,
    }
    write_json_atomic(run.folder / RESULT_FILE, result)  # last: the run counts from now on
    say(f"{header}: {result_line(result)}")
    return result


def _finished_results(plan: Plan) -> dict:
    """``{(row name, seed): result}`` of the planned runs that are finished."""
    results = {}
    for run in plan.runs:
        if run.finished:
            results[run.row.name, run.seed] = json.loads((run.folder / RESULT_FILE).read_text(encoding="utf-8"))
    return results


def ablation_summary(plan: Plan) -> dict:
    """What ``ablation.json`` holds: the settings, each row's changes, finished runs and their spread."""
    options = plan.options
    results = _finished_results(plan)
    rows = []
    for row in plan.rows:
        values = plan.row_values[row.name]
        runs = [dict(results[row.name, seed], folder=str(Path("runs") / row.name / f"seed_{seed}"))
                for seed in range(options.seeds) if (row.name, seed) in results]
        for run in runs:
            run.pop("config", None)
        hidden = ("data.root", "seed")
        changes = [[key, old, new] for key, old, new in config_differences(plan.reference, values)
                   if key not in hidden and not key.startswith("logging.")]
        rows.append({"name": row.name, "description": row.description, "source": row.source,
                     "schedule": describe_schedule(values), "changes": changes, "runs": runs,
                     "summary": spread([_run_numbers(run) for run in runs])})
    finished = sum(len(row["runs"]) for row in rows)
    return {
        "command": options.command,
        "data": str(options.data),
        "held_out": plan.held_out,
        "base": options.config or DEFAULT_BASE,
        "budget": {"steps": options.budget.steps, "minutes": options.budget.minutes},
        "seeds": options.seeds,
        "runs_planned": len(plan.runs),
        "runs_finished": finished,
        "threads": torch.get_num_threads(),
        "rows": rows,
    }


def _run_numbers(run: dict) -> dict:
    """A finished run's metrics with its steps and times, the numbers its row's spread is taken over."""
    timing = ("steps", "seconds_per_step", "train_s", "train_wall_s", "evaluation_s", "wall_s")
    return dict(run["metrics"], **{key: run[key] for key in timing})


def spread(runs_metrics: list) -> dict:
    """``{key: {"mean", "min", "max", "n"}}`` over the finite values of each metric of the runs."""
    keys: list = []
    for metrics in runs_metrics:
        keys += [key for key in metrics if key not in keys]
    summary = {}
    for key in keys:
        values = [float(m[key]) for m in runs_metrics if m.get(key) is not None and math.isfinite(float(m[key]))]
        summary[key] = ({"mean": sum(values) / len(values), "min": min(values), "max": max(values), "n": len(values)}
                        if values else {"mean": None, "min": None, "max": None, "n": 0})
    return summary


def run_ablation(options: AblationOptions) -> dict:
    """Trains and evaluates every planned run not finished yet; returns what ``ablation.json`` holds.

    The report (``ablation.md``, ``ablation.json``, ``ablation.png``) is rewritten after each run
    and when the loop is interrupted (``KeyboardInterrupt`` is then raised again), from the
    finished runs only.
    """
    plan = plan_ablation(options)
    options.out.mkdir(parents=True, exist_ok=True)
    finished = sum(run.finished for run in plan.runs)
    if options.report_only:
        say(f"writing the report of the {finished} finished run(s) of {len(plan.runs)}; training nothing")
        return write_reports(options.out, ablation_summary(plan))
    say(f"{len(plan.rows)} row(s) x {options.seeds} seed(s), {options.budget.describe()} each, on {options.data} "
        f"(held out: {', '.join(plan.held_out)}); {finished} of {len(plan.runs)} run(s) finished already")
    try:
        for run in plan.runs:
            if run.finished:
                say(f"{_header(plan, run)}: finished already ({run.folder}), not trained again")
                continue
            train_and_evaluate(plan, run)
            write_reports(options.out, ablation_summary(plan))
    except KeyboardInterrupt:
        write_reports(options.out, ablation_summary(plan))
        raise
    return write_reports(options.out, ablation_summary(plan))
