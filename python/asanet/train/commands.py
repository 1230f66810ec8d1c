"""``asanet train``: the three-phase trainer from the command line."""

from __future__ import annotations

import argparse
import copy
import functools

from .._arguments import parse_path, parse_size, positive_int, positive_number


def _phases(text: str) -> list[int]:
    try:
        phases = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"phases must look like 1,2,3, got {text!r}") from None
    if not phases or any(p not in (1, 2, 3) for p in phases) or phases != sorted(set(phases)):
        raise argparse.ArgumentTypeError(f"phases must be an increasing list from 1,2,3, got {text!r}")
    return phases


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train DepthNet and MotionNet (three phases)",
        description="Self-supervised training of DepthNet and MotionNet on snippets of a folder in the KITTI "
        "odometry layout (e.g. written by `asanet synth`). Writes config.yaml, log.jsonl, "
        "metrics.json and checkpoints/last.pt into --out. Several processes: "
        "`torchrun --nproc_per_node N -m asanet.cli train ...`.",
    )
    parser.add_argument("--data", required=True, type=parse_path,
                        help="data folder (sequences/NN/image_2, calib.txt, poses/)")
    parser.add_argument("--config", type=parse_path,
                        help="configuration: a YAML/JSON file or a preset (paper, small); default paper")
    parser.add_argument("--phases", type=_phases, help="phases to run, e.g. 1,2,3 (default from the configuration)")
    parser.add_argument("--epochs-per-phase", type=positive_int, help="epochs of every phase")
    parser.add_argument(
        "--size",
        type=functools.partial(parse_size, multiple=32, minimum=32),
        help="input WIDTHxHEIGHT, multiples of 32",
    )
    parser.add_argument("--batch-size", type=positive_int, help="snippets per step (over all processes)")
    parser.add_argument("--max-minutes", type=positive_number, help="wall-time budget, split over the epochs")
    parser.add_argument("--resume", metavar="CKPT", type=parse_path,
                        help="continue from this checkpoint (same configuration)")
    parser.add_argument("--out", type=parse_path, help="run folder (default runs/train)")
    parser.add_argument("--device", help="cpu (default) or cuda")
    parser.add_argument("--pretrained", metavar="PATH", type=parse_path,
                        help="local torchvision ResNet checkpoint for the encoders")
    parser.add_argument(
        "--baseline",
        action="store_true",
        help="the Monodepth2-style baseline: plain ResNet PoseNet, no geometric term, phase 1",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override any configuration field, e.g. --set optim.learning_rate=2e-4",
    )
    parser.add_argument("--overwrite", action="store_true", help="start a new run in a folder that holds one")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run_train)


def overrides_from_args(args: argparse.Namespace) -> list[dict]:
    from .config import parse_override

    overrides: list[dict] = [{"data": {"root": args.data}}]
    if args.baseline:
        overrides.append(
            {
                "model": {"pose_network": "resnet"},
                "objective": {"geometric_weight": 0.0},
                "schedule": {"phases": [1], "epochs_per_phase": [10]},
            }
        )
    if args.phases is not None:
        overrides.append({"schedule": {"phases": args.phases}})
    if args.size is not None:
        overrides.append({"data": {"size": list(args.size)}})
    if args.batch_size is not None:
        overrides.append({"optim": {"batch_size": args.batch_size}})
    if args.max_minutes is not None:
        overrides.append({"schedule": {"max_minutes": args.max_minutes}})
    if args.out is not None:
        overrides.append({"logging": {"out": args.out}})
    if args.device is not None:
        overrides.append({"device": args.device})
    if args.pretrained is not None:
        overrides.append({"model": {"pretrained": args.pretrained}})
    if args.quiet:
        overrides.append({"logging": {"progress": False}})
    overrides.extend(parse_override(text) for text in args.set)
    return overrides


def resolve_config(args: argparse.Namespace):
    """The configuration the arguments describe (preset/file, then flags, then ``--set``)."""
    from .config import apply_overrides, config_from_dict, config_to_dict, load_config

    base = config_to_dict(load_config(args.config))
    values = apply_overrides(copy.deepcopy(base), overrides_from_args(args))
    schedule = values["schedule"]
    if args.epochs_per_phase is not None:
        schedule["epochs_per_phase"] = [args.epochs_per_phase] * len(schedule["phases"])
    elif len(schedule["epochs_per_phase"]) != len(schedule["phases"]):
        # --phases chose a subset: keep each chosen phase's epochs from the configuration's plan
        by_phase = dict(zip(base["schedule"]["phases"], base["schedule"]["epochs_per_phase"]))
        schedule["epochs_per_phase"] = [by_phase.get(phase, 10) for phase in schedule["phases"]]
    return config_from_dict(values)


def run_train(args: argparse.Namespace) -> int:
    from .trainer import train

    config = resolve_config(args)
    summary = train(config, resume=args.resume, overwrite=args.overwrite)
    from .validation import validation_headline

    headline = validation_headline(summary) or "no validation"
    print(f"trained {config.schedule.phases} into {config.logging.out}: {headline}")
    return 0
