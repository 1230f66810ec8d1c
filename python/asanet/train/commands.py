"""``asanet train``: the three-phase trainer from the command line."""

from __future__ import annotations

import argparse
import copy
import functools
import sys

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
        description="Self-supervised training of DepthNet and MotionNet on snippets of KITTI raw (split files in "
        "Monodepth2's format, or an Eigen-Zhou split derived from the folder), of a folder in the KITTI odometry "
        "layout (e.g. written by `asanet synth`), or of videos and frame folders with their intrinsics. Every "
        "frame the snippets need is checked before the first step. Writes config.yaml, log.jsonl, metrics.json and "
        "checkpoints/last.pt into --out. Several processes: `torchrun --nproc_per_node N -m asanet.cli train ...`.",
    )
    parser.add_argument("--data", required=True, type=parse_path,
                        help="KITTI raw folder, KITTI odometry-layout folder, or a folder of videos / frame folders "
                        "(or one video)")
    parser.add_argument("--config", type=parse_path,
                        help="configuration: a YAML/JSON file or a preset (paper, kitti-eigen-zhou, kitti-odometry, "
                        "small); default paper")
    parser.add_argument("--dataset", help="what --data holds: kitti_raw, kitti_odometry or videos (default: "
                        "recognised from the folder)")
    parser.add_argument("--train-split", type=parse_path, metavar="FILE",
                        help="split file, Monodepth2's format ('<date>/<drive> <frame> l|r', or '<seq> <frame> l|r')")
    parser.add_argument("--val-split", type=parse_path, metavar="FILE",
                        help="held-out split file (default val_files.txt beside --train-split)")
    parser.add_argument("--intrinsics", type=parse_path, metavar="FILE",
                        help="videos: intrinsics file (one K, or a line 'NAME: fx fy cx cy' per video)")
    for name in ("fx", "fy", "cx", "cy"):
        parser.add_argument(f"--{name}", type=float, help=f"videos: intrinsic {name} of the original frames, pixels")
    parser.add_argument("--cache-dir", type=parse_path, metavar="DIR",
                        help="videos: where they are decoded once (default ~/.cache/asanet/frames)")
    parser.add_argument("--phases", type=_phases, help="phases to run, e.g. 1,2,3 (default from the configuration)")
    parser.add_argument("--epochs-per-phase", type=positive_int, help="epochs of every phase")
    parser.add_argument(
        "--size",
        type=functools.partial(parse_size, multiple=32, minimum=64),
        help="input WIDTHxHEIGHT, multiples of 32, at least 64",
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
    overrides.extend(_data_overrides(args))
    overrides.extend(parse_override(text) for text in args.set)
    return overrides


def _data_overrides(args: argparse.Namespace) -> list[dict]:
    """The ``data`` fields of ``--dataset``, the split files, the intrinsics and the cache."""
    data: dict = {}
    for flag, key in (("dataset", "dataset"), ("train_split", "train_split"), ("val_split", "val_split"),
                      ("cache_dir", "cache_dir")):
        if getattr(args, flag) is not None:
            data[key] = getattr(args, flag)
    values = [args.fx, args.fy, args.cx, args.cy]
    if any(value is not None for value in values):
        if any(value is None for value in values):
            raise ValueError("--fx, --fy, --cx and --cy go together: give all four")
        if args.intrinsics is not None:
            raise ValueError("give --intrinsics FILE or --fx --fy --cx --cy, not both")
        data["intrinsics"] = values
    elif args.intrinsics is not None:
        data["intrinsics"] = args.intrinsics
    return [{"data": data}] if data else []


def resolve_config(args: argparse.Namespace):
    """The configuration the arguments describe (preset/file, then flags, then ``--set``)."""
    from .config import apply_overrides, config_from_dict, config_to_dict, load_config
    from .data import detect_dataset

    base = config_to_dict(load_config(args.config))
    values = apply_overrides(copy.deepcopy(base), overrides_from_args(args))
    schedule = values["schedule"]
    if args.epochs_per_phase is not None:
        schedule["epochs_per_phase"] = [args.epochs_per_phase] * len(schedule["phases"])
    elif len(schedule["epochs_per_phase"]) != len(schedule["phases"]):
        # --phases chose a subset: keep each chosen phase's epochs from the configuration's plan
        by_phase = dict(zip(base["schedule"]["phases"], base["schedule"]["epochs_per_phase"]))
        schedule["epochs_per_phase"] = [by_phase.get(phase, 10) for phase in schedule["phases"]]
    if values["data"]["dataset"] == "auto":  # the run saves what it trained on
        values["data"]["dataset"] = detect_dataset(values["data"]["root"])
    return config_from_dict(values)


def decay_covers_the_run(config) -> str:
    """A warning where ``optim.lr_decay_epochs`` spans every epoch of the run (a short run with
    ``--epochs-per-phase``): then no step trains at ``optim.learning_rate``; else ``""``."""
    optim = config.optim
    epochs = sum(config.schedule.epochs_per_phase)
    if optim.lr_decay_epochs < epochs or optim.lr_decay_factor == 1.0:
        return ""
    return (f"optim.lr_decay_epochs ({optim.lr_decay_epochs}) covers all {epochs} epochs of the run, so every step "
            f"trains at the decayed learning rate ({optim.learning_rate * optim.lr_decay_factor:g}, not "
            f"{optim.learning_rate:g}); --set optim.lr_decay_epochs=N with N below {epochs} keeps the first epochs "
            "at the full rate")


def run_train(args: argparse.Namespace) -> int:
    from .data import describe_data
    from .trainer import train

    config = resolve_config(args)
    print(describe_data(config.data))
    warning = decay_covers_the_run(config)
    if warning:
        print(f"asanet train: warning: {warning}", file=sys.stderr)
    summary = train(config, resume=args.resume, overwrite=args.overwrite)
    from .validation import validation_headline

    headline = validation_headline(summary) or "no validation"
    print(f"trained {config.schedule.phases} into {config.logging.out}: {headline}")
    return 0
