"""The demo: synthetic data, three-phase training, evaluation against the untrained networks.

``run_demo`` (``asanet demo``) on a fresh machine:

1. writes 3 synthetic dynamic street sequences (200 frames at 160x64; exact depth, poses and
   moving-object masks) into ``OUT/data``, or reuses them;
2. evaluates the untrained networks on the held-out third sequence;
3. trains DepthNet and MotionNet through phases 1-3 with the ``small`` configuration for the
   time budget (``OUT/train``: the trainer's run folder), and with ``baseline`` the
   Monodepth2-style baseline with the same budget (``OUT/baseline``);
4. evaluates the trained networks the same way: depth (median-scaled and unscaled, all, static
   and moving-object pixels), ego-motion (translation direction, KITTI segment errors, ATE and
   the 5-frame ATE after 7-DoF alignment) and ``M_dynamic`` against the true movers;
5. writes ``OUT/metrics.json``, ``OUT/report.md`` and the pictures in ``OUT/pictures``.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from .._atomic import write_json_atomic
from .._progress import ProgressLine
from ..eval.model import InferenceModel, load_model

#: What the demo generates: the learning benchmark's data (docs/training.md).
DEMO_SEQUENCES, DEMO_FRAMES, DEMO_SIZE = 3, 200, (160, 64)

#: Steps of each of the small configuration's 9 epochs: a budget sized for about 10 minutes on two
#: cores (docs/performance.md, demo).
DEMO_STEPS_PER_EPOCH = 80


@dataclass(frozen=True)
class DemoOptions:
    """What ``asanet demo`` was asked for (see :func:`run_demo`).

    Each training run takes the ``small`` configuration's 9 epochs of ``steps_per_epoch`` steps
    (0 = whole epochs): a step budget, so the result does not depend on the machine's speed or
    load. The default, 80 (720 steps), is sized for about 10 minutes on two idle cores (the time
    a step takes: docs/performance.md, demo). ``minutes`` (0 = none) caps each run's wall time as
    well.
    """

    out: Path = Path("runs/demo")
    minutes: float = 0.0
    baseline: bool = False
    overwrite: bool = False
    frames: int = DEMO_FRAMES
    data_seed: int = 0
    seed: int = 0
    progress: bool = True
    steps_per_epoch: int = DEMO_STEPS_PER_EPOCH


def say(message: str) -> None:
    print(f"[demo] {message}", file=sys.stderr, flush=True)


def ensure_data(folder: Path, frames: int, seed: int, progress: bool) -> Path:
    """The demo's synthetic sequences in ``folder``, written unless a complete set is there."""
    from ..data.synthetic import SyntheticConfig, write_synthetic_dataset

    config = SyntheticConfig(sequences=DEMO_SEQUENCES, frames=frames, width=DEMO_SIZE[0], height=DEMO_SIZE[1],
                             seed=seed)
    last = f"{DEMO_SEQUENCES - 1:02d}"  # its frames are rendered last: all there, the set is complete
    frames_there = len(list(folder.glob(f"sequences/{last}/image_2/*.png")))
    if (folder / "poses" / f"{last}.txt").is_file() and frames_there == frames:
        say(f"reusing the synthetic sequences in {folder}")
        return folder
    say(f"writing {DEMO_SEQUENCES} synthetic sequences of {frames} frames at {DEMO_SIZE[0]}x{DEMO_SIZE[1]} "
        f"to {folder}")
    write_synthetic_dataset(folder, config, workers=1, progress=ProgressLine("synth", "frames") if progress else None)
    return folder


def training_config(options: DemoOptions, data: Path, baseline: bool):
    """The ``small`` configuration on the demo data with the demo's budget (the baseline's if asked)."""
    from ..train import load_config

    overrides: dict = {
        "data": {"root": str(data)},
        "seed": options.seed,
        "schedule": {"max_minutes": options.minutes, "max_steps_per_epoch": options.steps_per_epoch},
        "logging": {"out": str(options.out / ("baseline" if baseline else "train")), "progress": options.progress},
    }
    if baseline:  # the trainer's --baseline: plain PoseNet, no geometric term, phase 1 only
        overrides["model"] = {"pose_network": "resnet"}
        overrides["objective"] = {"geometric_weight": 0.0}
        overrides["schedule"].update({"phases": [1], "epochs_per_phase": [9]})
    return load_config("small", overrides)


def evaluate(model: InferenceModel, data: Path, sequence: str) -> dict:
    """Every demo metric of ``model`` on the held-out ``sequence`` (flat, JSON-ready)."""
    from ..data import KittiOdometryDataset
    from ..eval.odometry import evaluate_odometry
    from ..train.validation import validate

    dataset = KittiOdometryDataset(data, [sequence], size=model.size)
    summary = validate(model.system, model.config.objective, dataset, range(len(dataset)), model.device)
    odometry = evaluate_odometry(model, data, sequence)
    depth = summary["depth"]
    metrics = {
        "abs_rel": depth["all"]["median_scaled"]["abs_rel"],
        "abs_rel_static": depth["static"]["median_scaled"]["abs_rel"],
        "abs_rel_moving": depth["moving"]["median_scaled"]["abs_rel"],
        "sq_rel": depth["all"]["median_scaled"]["sq_rel"],
        "rmse": depth["all"]["median_scaled"]["rmse"],
        "rmse_log": depth["all"]["median_scaled"]["rmse_log"],
        "a1": depth["all"]["median_scaled"]["a1"],
        "abs_rel_unscaled": depth["all"]["unscaled"]["abs_rel"],
        "scale_ratio_median": depth["all"]["scale_ratio_median"],
        "scale_ratio_std": depth["all"]["scale_ratio_std"],
        "cosine_prev": summary["cosine_prev"],
        "cosine_next": summary["cosine_next"],
        **{key: odometry["metrics"][key] for key in ("t_err", "r_err", "ate", "ate_5frame", "rpe_trans", "rpe_rot")},
        **{f"{name}_{key}": summary[f"{name}_{key}"] for name in ("dynamic", "attention")
           for key in ("precision", "recall", "iou", "share")},
        "movers_share": summary["movers_share"],
        "snippets": summary["snippets"],
    }
    return {"metrics": metrics, "depth": depth, "trajectory": odometry}


def train_run(name: str, run_config, options: DemoOptions) -> tuple[dict, InferenceModel]:
    """Trains one of the demo's runs (``"asanet"`` or ``"baseline"``) with ``run_config``; returns
    what the summary records of it (wall time, run folder, steps) and its trained networks."""
    from ..train import train

    budget = f"{sum(run_config.schedule.epochs_per_phase)} epochs of {options.steps_per_epoch or 'all'} steps"
    if options.minutes:
        budget += f", at most {options.minutes:g} min"
    say(f"training {'ASANet (phases 1, 2, 3)' if name == 'asanet' else 'the Monodepth2-style baseline'} "
        f"({budget}) into {run_config.logging.out}")
    run_started = time.perf_counter()
    last_validation = train(run_config, overwrite=True)
    record = {"wall_s": time.perf_counter() - run_started, "run": run_config.logging.out,
              "steps": int(last_validation.get("step", 0))}
    return record, load_model(Path(run_config.logging.out))


def run_demo(options: DemoOptions) -> dict:
    """Runs the whole demo (see the module docstring); returns what ``metrics.json`` holds.

    Raises:
        FileExistsError: ``options.out`` holds an earlier demo's report and ``overwrite`` is off.
    """
    from ..train.data import held_out_split
    from .pictures import draw_pictures
    from .report import write_report

    started = time.perf_counter()
    out = options.out
    if (out / "report.md").exists() and not options.overwrite:
        raise FileExistsError(
            f"{out} holds a demo report already; pass --overwrite to run again, or --out another folder"
        )
    out.mkdir(parents=True, exist_ok=True)
    data = ensure_data(out / "data", options.frames, options.data_seed, options.progress)
    config = training_config(options, data, baseline=False)
    _, held_out = held_out_split(config.data)
    sequence = held_out[0]

    say(f"evaluating the untrained networks on held-out sequence {sequence}")
    untrained = InferenceModel.untrained(config)
    results = {"untrained": evaluate(untrained, data, sequence)}
    runs = [("asanet", config)] + ([("baseline", training_config(options, data, True))] if options.baseline else [])
    models = {"untrained": untrained}
    training = {}
    for name, run_config in runs:
        training[name], models[name] = train_run(name, run_config, options)
        say(f"evaluating the trained {name} networks")
        results[name] = evaluate(models[name], data, sequence)
    say("drawing the pictures")
    pictures = draw_pictures(out / "pictures", models, results, data, sequence)
    summary = {
        "data": {"folder": str(data), "sequences": DEMO_SEQUENCES, "frames": options.frames,
                 "size": list(DEMO_SIZE), "seed": options.data_seed, "held_out": sequence},
        "minutes": options.minutes,
        "steps_per_epoch": options.steps_per_epoch,
        "training": training,
        "metrics": {name: result["metrics"] for name, result in results.items()},
        "depth": {name: result["depth"] for name, result in results.items()},
        "pictures": [str(path.relative_to(out)) for path in pictures],
        "criteria": criteria(results),
        "threads": torch.get_num_threads(),
        "wall_s": time.perf_counter() - started,
    }
    write_json_atomic(out / "metrics.json", summary)
    write_report(out / "report.md", summary)
    return summary


def criteria(results: dict) -> dict:
    """The demo's claims, checked: trained AbsRel >= 40 % below the untrained one, t_err lower."""
    before, after = results["untrained"]["metrics"], results["asanet"]["metrics"]
    reduction = 1.0 - after["abs_rel"] / before["abs_rel"]
    comparable = math.isfinite(after["t_err"]) and math.isfinite(before["t_err"])
    t_lower = after["t_err"] < before["t_err"] if comparable else None
    return {"abs_rel_reduction": reduction, "abs_rel_40_percent_lower": reduction >= 0.4, "t_err_lower": t_lower}


__all__ = ["DEMO_FRAMES", "DEMO_STEPS_PER_EPOCH", "DEMO_SEQUENCES", "DEMO_SIZE", "DemoOptions", "evaluate", "run_demo"]
