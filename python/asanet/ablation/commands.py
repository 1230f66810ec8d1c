"""``asanet ablate``: the rows of the ablation trained over seeds with one budget, evaluated, reported."""

from __future__ import annotations

import argparse
import shlex
import sys

from .._arguments import parse_path, path_argument, positive_int, positive_number
from .rows import BUILTIN_ROWS, Budget, parse_row_argument


def _row_names(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",")]
    if not text.strip() or any(not name for name in names):
        raise argparse.ArgumentTypeError(f"expected row names separated by commas (e.g. monodepth2,full), got {text!r}")
    return names


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "ablate",
        help="train the ablation's rows (monodepth2 -> +geometric -> +asanet -> full, paper) over seeds, and compare",
        description=(
            "Trains every row (a named configuration overlay on one base) with the same data, budget and seeds, "
            "evaluates each run on the held-out sequences (depth on all, static and moving-object pixels, "
            "odometry, M_dynamic against the true movers) and writes OUT/ablation.md, ablation.json and "
            "ablation.png (learning curves). A finished row and seed in OUT is not trained again; an interrupted "
            "one continues from its last checkpoint. Built-in rows: "
            + "; ".join(f"{name}: {row.description}" for name, row in BUILTIN_ROWS.items()) + "."
        ),
    )
    parser.add_argument("--data", required=True, type=path_argument,
                        help="data folder in the KITTI odometry layout (e.g. written by `asanet synth`)")
    parser.add_argument("--rows", required=True, type=_row_names, metavar="ROW[,ROW...]",
                        help=f"the rows, in order: {', '.join(BUILTIN_ROWS)} or a name given with --row")
    budget = parser.add_mutually_exclusive_group(required=True)
    budget.add_argument("--steps", type=positive_int,
                        help="optimiser steps of every run, split into equal epochs in the proportion of each row's "
                        "schedule.epochs_per_phase")
    budget.add_argument("--minutes", type=positive_number, help="wall-time budget of every run, minutes")
    parser.add_argument("--seeds", required=True, type=positive_int, metavar="K",
                        help="train every row with the seeds 0 .. K-1")
    parser.add_argument("--out", required=True, type=path_argument, help="the ablation's folder")
    parser.add_argument("--config", type=parse_path, metavar="BASE",
                        help="the base configuration: a YAML/JSON file or a preset (paper, small); default small")
    parser.add_argument("--row", action="append", default=[], metavar="NAME=PATH.yaml",
                        help="add a row: a YAML file of the configuration fields it changes on the base "
                        "(select it with --rows)")
    parser.add_argument("--report-only", action="store_true",
                        help="rewrite the report from the finished runs; train nothing")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(run=run)


def command_line(args: argparse.Namespace) -> str:
    """The command that trains this ablation (without ``--quiet`` and ``--report-only``), for the report."""
    words = ["asanet", "ablate", "--data", str(args.data), "--rows", ",".join(args.rows)]
    words += ["--steps", str(args.steps)] if args.steps is not None else ["--minutes", f"{args.minutes:g}"]
    words += ["--seeds", str(args.seeds), "--out", str(args.out)]
    words += ["--config", args.config] if args.config else []
    for row in args.row:
        words += ["--row", row]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    from .run import AblationOptions, run_ablation

    budget = Budget(steps=args.steps, minutes=args.minutes)
    options = AblationOptions(
        data=args.data, rows=tuple(args.rows), budget=budget, seeds=args.seeds, out=args.out, config=args.config,
        row_files=tuple(parse_row_argument(text) for text in args.row), progress=not args.quiet,
        report_only=args.report_only, command=command_line(args),
    )
    try:
        summary = run_ablation(options)
    except KeyboardInterrupt:
        print(f"asanet ablate: interrupted; the finished runs are kept and reported in {args.out / 'ablation.md'}; "
              "the same command continues", file=sys.stderr)
        return 130
    print(f"wrote {args.out / 'ablation.md'}, ablation.json and ablation.png "
          f"({summary['runs_finished']} of {summary['runs_planned']} runs finished)")
    return 0
