"""``asanet synth``, ``asanet export-gt-depth`` and ``asanet kitti-split``."""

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


def run_kitti_split(args: argparse.Namespace) -> int:
    from .splits import eigen_zhou_split, write_split_files

    out = Path(args.out)
    targets = [out / "train_files.txt", out / "val_files.txt"]
    existing = [str(path) for path in targets if path.exists()]
    if existing and not args.overwrite:
        raise FileExistsError(f"{existing[0]} exists; pass --overwrite to replace it")
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out} is a file; it must be a folder")
    split = eigen_zhou_split(args.data, stride=args.stride, sides=args.cameras, val_fraction=args.val_fraction,
                             min_speed=args.min_speed, progress=ProgressLine("kitti-split", "drives"))
    train_path, val_path = write_split_files(out, split)
    print(f"wrote {len(split.train)} training lines to {train_path} and {len(split.val)} validation lines to "
          f"{val_path} ({len(split.drives)} drives; {len(split.test_drives)} Eigen test drives and "
          f"{split.static_frames} static frames left out)")
    if split.without_speed:
        print(f"{len(split.without_speed)} drive(s) have no oxts/data: all their frames were kept "
              f"(e.g. {split.without_speed[0]})")
    return 0


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1), got {text!r}") from None
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1), got {text!r}")
    return value


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def _sides(text: str) -> list[str]:
    sides = [part.strip() for part in text.split(",") if part.strip()]
    if not sides or any(side not in ("l", "r") for side in sides) or len(set(sides)) < len(sides):
        raise argparse.ArgumentTypeError(f"cameras must be l, r or l,r, got {text!r}")
    return sides


def _register_kitti_split(subparsers) -> None:
    split = subparsers.add_parser(
        "kitti-split", help="write an Eigen-Zhou training split (train_files.txt, val_files.txt) of a KITTI raw folder",
        description=(
            "Lists every frame of the KITTI raw drives that has both neighbours, leaves out the 28 drives of the "
            "Eigen test split and the frames where the car stands still (OXTS speed below --min-speed, where "
            "oxts/data exists), and holds out a fixed --val-fraction of the lines (by a hash of each line). Writes "
            "Monodepth2's split format, for `asanet train --train-split` (docs/training.md, data)."
        ),
    )
    split.add_argument("--data", required=True, type=parse_path, help="KITTI raw folder (Monodepth2 layout)")
    split.add_argument("--out", required=True, type=parse_path, help="folder for train_files.txt and val_files.txt")
    split.add_argument("--cameras", type=_sides, default=["l", "r"], help="l, r or l,r (default l,r)")
    split.add_argument("--stride", type=int, default=1, help="neighbours at frame +- stride (default 1)")
    split.add_argument("--val-fraction", type=_fraction, default=0.1, help="share held out (default 0.1)")
    split.add_argument("--min-speed", type=_non_negative, default=1.0,
                       help="frames slower than this, m/s, are static and left out (default 1; 0 keeps all)")
    split.add_argument("--overwrite", action="store_true", help="replace existing split files")
    split.set_defaults(run=run_kitti_split)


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
    _register_kitti_split(subparsers)
