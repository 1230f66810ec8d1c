"""``asanet synth`` and ``asanet export-gt-depth``."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from .._arguments import parse_path, parse_size
from .._progress import ProgressLine


def run_synth(args: argparse.Namespace) -> int:
    from .synthetic import SyntheticConfig, write_synthetic_dataset

    width, height = args.size
    config = SyntheticConfig(sequences=args.sequences, frames=args.frames, width=width, height=height,
                             movers=args.movers, seed=args.seed, supersample=args.supersample)
    out = write_synthetic_dataset(args.out, config, workers=args.workers,
                                  progress=ProgressLine("synth", "frames"))
    print(f"wrote {config.sequences} sequences of {config.frames} frames ({width}x{height}) to {out}")
    return 0


def run_export_gt_depth(args: argparse.Namespace) -> int:
    from .ground_truth import export_ground_truth_depth

    out = Path(args.out)
    if out.exists() and not args.overwrite:
        print(f"{out} exists; nothing to do (pass --overwrite to export again)")
        return 0
    export_ground_truth_depth(args.data_path, args.split_file, out, progress=ProgressLine("export-gt-depth", "images"))
    print(f"wrote ground-truth depth of {args.split_file} to {out}")
    return 0


def register(subparsers) -> None:
    synth = subparsers.add_parser(
        "synth", help="generate synthetic dynamic driving scenes (KITTI odometry layout, exact ground truth)",
        description="Ray-casts dynamic street scenes with exact depth, camera poses and moving-object masks.",
    )
    synth.add_argument("--out", required=True, type=parse_path, help="output folder")
    synth.add_argument("--sequences", type=int, default=4, help="number of sequences (default 4)")
    synth.add_argument("--frames", type=int, default=200, help="frames per sequence (default 200)")
    synth.add_argument("--size", type=parse_size, default=(640, 192), help="WIDTHxHEIGHT (default 640x192)")
    synth.add_argument("--movers", type=int, default=4, help="moving cars per sequence (default 4)")
    synth.add_argument("--seed", type=int, default=0, help="random seed (default 0); same seed, same files")
    synth.add_argument("--supersample", type=int, default=1, help="colour rays per pixel per axis (default 1)")
    workers = min(2, os.cpu_count() or 1)
    synth.add_argument("--workers", type=int, default=workers, help=f"rendering processes (default {workers})")
    synth.set_defaults(run=run_synth)

    export = subparsers.add_parser(
        "export-gt-depth", help="write Velodyne ground-truth depth of a KITTI raw split (e.g. Eigen) to an .npz",
        description=(
            "Projects the Velodyne scans of a split into camera 2 (docs/evaluation.md, depth) and writes them once."
        ),
    )
    export.add_argument("--data-path", required=True, type=parse_path, help="KITTI raw folder (Monodepth2 layout)")
    export.add_argument("--split-file", required=True, type=parse_path,
                        help="split file, lines '<date>/<drive> <frame> l|r'")
    export.add_argument("--out", required=True, type=parse_path, help="output .npz file")
    export.add_argument("--overwrite", action="store_true", help="export again if --out exists")
    export.set_defaults(run=run_export_gt_depth)
