"""``asanet demo``: the main job on the built-in synthetic data."""

from __future__ import annotations

import argparse
from pathlib import Path

from .._arguments import path_argument, positive_number
from .run import DEMO_STEPS_PER_EPOCH


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="generate synthetic video, train all three phases (~10 min on 2 cores), evaluate, write a report",
        description=(
            "The main job: writes 3 synthetic dynamic street sequences (160x64), trains DepthNet and MotionNet "
            "through phases 1-3 with the small configuration, and evaluates them on the held-out sequence "
            "beside the untrained networks: depth (AbsRel ...), odometry (t_err, ATE) and M_dynamic against "
            "the true moving objects. Writes OUT/report.md, OUT/metrics.json and OUT/pictures/."
        ),
    )
    parser.add_argument("--out", type=path_argument, default=Path("runs/demo"),
                        help="output folder (default runs/demo)")
    parser.add_argument("--minutes", type=positive_number,
                        help="also cap each training run's wall time, minutes (default: no cap)")
    parser.add_argument("--baseline", action="store_true",
                        help="also train the Monodepth2-style baseline with the same budget, and compare")
    parser.add_argument("--frames", type=int, default=200, help="frames per synthetic sequence (default 200)")
    parser.add_argument("--steps-per-epoch", type=int, default=DEMO_STEPS_PER_EPOCH,
                        help=f"steps of each of the 9 epochs (default {DEMO_STEPS_PER_EPOCH}: about 10 minutes on 2 "
                        "cores; 0 = whole epochs)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--overwrite", action="store_true", help="run again into an --out that holds a report")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from .report import demo_headline
    from .run import DemoOptions, run_demo

    if args.steps_per_epoch < 0:
        raise ValueError(f"--steps-per-epoch must be 0 (whole epochs) or positive, got {args.steps_per_epoch}")
    if args.frames < 20:
        raise ValueError(f"--frames must be at least 20 (a held-out sequence needs snippets), got {args.frames}")
    summary = run_demo(DemoOptions(out=args.out, minutes=args.minutes or 0.0, baseline=args.baseline,
                                   overwrite=args.overwrite, frames=args.frames, progress=not args.quiet,
                                   steps_per_epoch=args.steps_per_epoch))
    print(demo_headline(summary))
    print(f"report: {args.out / 'report.md'}")
    return 0
