"""``asanet eval-odometry GT EST``: odometry metrics of an estimated trajectory file against ground truth.

The command is registered with the model-based form in :mod:`asanet.eval.commands`."""

from __future__ import annotations

import argparse
import math
from typing import Any

from .._arguments import path_argument
from .._atomic import write_json_atomic
from .alignment import ALIGNMENTS, align_trajectories
from .metrics import KITTI_SEGMENT_LENGTHS, KITTI_SEGMENT_STEP, odometry_metrics
from .trajectory_io import associate_trajectories, detect_trajectory_format, read_trajectory


def add_file_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``asanet eval-odometry GT EST`` (registered by :mod:`asanet.eval.commands`)."""
    parser.add_argument("gt", type=path_argument, nargs="?", help="ground-truth trajectory file (KITTI or TUM)")
    parser.add_argument("est", type=path_argument, nargs="?", help="estimated trajectory file, same format")
    parser.add_argument("--align", choices=ALIGNMENTS, default="7dof", help="alignment of the estimate (default 7dof)")
    parser.add_argument("--format", choices=("auto", "kitti", "tum"), default="auto",
                        help="file format (default: from the count of numbers per line)")
    parser.add_argument("--max-time-difference", type=float, default=0.01,
                        help="TUM association: largest timestamp difference in seconds (default 0.01)")
    parser.add_argument("--lengths", type=float, nargs="+", default=list(KITTI_SEGMENT_LENGTHS),
                        help="segment lengths in metres (default: KITTI's 100 ... 800)")
    parser.add_argument("--step", type=int, default=KITTI_SEGMENT_STEP,
                        help="frames between segment starts (default 10)")
    parser.add_argument("--json", type=path_argument, help="also write the metrics to this JSON file")
    parser.add_argument("--plot", type=path_argument, help="draw the aligned trajectories (top view) into this PNG")


def run_files(args: argparse.Namespace) -> int:
    """``asanet eval-odometry GT EST``: metrics of an estimated trajectory file."""
    gt_format = detect_trajectory_format(args.gt) if args.format == "auto" else args.format
    est_format = detect_trajectory_format(args.est) if args.format == "auto" else args.format
    if gt_format != est_format:
        raise ValueError(f"{args.gt} is a {gt_format} file but {args.est} is a {est_format} file")
    gt = read_trajectory(args.gt, gt_format)
    est = read_trajectory(args.est, est_format)
    if gt_format == "tum":
        gt, est = associate_trajectories(gt, est, args.max_time_difference)
    lengths = [int(length) if float(length).is_integer() else length for length in args.lengths]
    metrics = odometry_metrics(gt.poses, est.poses, align=args.align, lengths=lengths, step=args.step)
    print(format_metrics(metrics))
    if args.json is not None:
        write_json_atomic(args.json, {"gt": str(args.gt), "est": str(args.est), "format": gt_format, **metrics})
    if args.plot is not None:
        from .plot import draw_top_view

        aligned = align_trajectories(gt.poses, est.poses, args.align)
        title = (f"t_err {_number(metrics['t_err'], '%')}  r_err {_number(metrics['r_err'], ' deg/100m')}  "
                 f"ATE {metrics['ate']:.3f} m")
        labels = (f"ground truth ({args.gt.name})", f"estimate ({args.est.name}, {args.align})")
        draw_top_view(args.plot, [aligned.gt[:, :3, 3], aligned.est[:, :3, 3]], labels=labels, title=title)
    return 0


def _number(value: float, unit: str, digits: int = 3) -> str:
    return "n/a" if math.isnan(value) else f"{value:.{digits}f}{unit}"


def format_metrics(metrics: dict[str, Any]) -> str:
    """The metrics as aligned text lines."""
    lines = [
        f"frames        {metrics['frames']}  (align {metrics['align']}, scale {metrics['scale']:.6f})",
        f"t_err         {_number(metrics['t_err'], ' %')}  over {metrics['segments']} segments",
        f"r_err         {_number(metrics['r_err'], ' deg/100m')}",
        f"ATE           {metrics['ate']:.4f} m",
        f"RPE trans     {metrics['rpe_trans']:.4f} m",
        f"RPE rot       {metrics['rpe_rot']:.4f} deg",
    ]
    for length, errors in metrics["per_length"].items():
        lines.append(
            f"  {length:>6g} m   t_err {errors['t_err']:.3f} %   r_err {errors['r_err']:.3f} deg/100m"
            f"   ({errors['segments']} segments)"
        )
    return "\n".join(lines)
