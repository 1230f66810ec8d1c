"""The main job, until the trainer and its demo command land: the whole pipeline that exists
today, end to end, on the built-in synthetic data.

1. ``asanet synth``: a small dynamic driving sequence with exact depth, poses and moving-object
   masks (KITTI odometry layout).
2. View synthesis with the ground truth through the fused operators (``asanet.ops``): warping the
   neighbours into each target frame with the true depth and ego-motion explains the static
   scene, not the moving cars. That gap is what ASANet's motion field and auto-selecting rule
   close (paper §3.2-3.3).
3. The networks (``asanet.networks``): DepthNet and MotionNet on a snippet, and the latency of
   the visual-odometry path.
4. Odometry evaluation (``asanet.geometry`` and ``asanet eval-odometry``): a noisy visual-odometry
   estimate, chained from frame-to-frame motions, against the ground truth after Sim(3) alignment.

    python scripts/demo.py [--out runs/demo] [--frames 40] [--size 320x96]
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch

from asanet import geometry, ops
from asanet._atomic import write_json_atomic
from asanet.cli import main as asanet_command
from asanet.cli import parse_size
from asanet.data import KittiOdometryDataset
from asanet.networks import DepthNet, MotionNet

#: The networks take sides that are multiples of 32, at least 64 (their U-Net decoders).
network_size = functools.partial(parse_size, multiple=32, minimum=64)


def generate(data_dir: Path, frames: int, size: tuple[int, int]) -> None:
    print(f"[1/4] synthetic data: 1 sequence of {frames} frames at {size[0]}x{size[1]} -> {data_dir}")
    status = asanet_command(["synth", "--out", str(data_dir), "--sequences", "1", "--frames", str(frames),
                             "--size", f"{size[0]}x{size[1]}", "--seed", "0"])
    if status != 0:
        raise SystemExit(f"asanet synth failed with status {status}")


def ground_truth_view_synthesis(dataset: KittiOdometryDataset) -> dict:
    """Photometric errors of the true rigid warp on static and on moving pixels (docs/operators.md)."""
    print(f"[2/4] view synthesis with the true depth and ego-motion over {len(dataset)} snippets")
    sums = {name: [] for name in ("static_rigid", "moving_rigid", "static_identity", "moving_identity",
                                  "auto_mask_moving", "auto_mask_static")}
    for index in range(len(dataset)):
        sample = dataset[index]
        target = sample["image"][None]
        depth = sample["depth_gt"][None]
        has_depth = depth > 0  # the sky has no depth
        pe_rigid, pe_identity = [], []
        for source_key, pose_key in (("image_prev", "prev_T_tgt"), ("image_next", "next_T_tgt")):
            source = sample[source_key][None]
            # Sky pixels (no depth) are warped as if very far away.
            warped = ops.inverse_warp(source, torch.where(has_depth, depth, torch.full_like(depth, 1e4)),
                                      sample["K"], sample[pose_key][None]).warped
            pe_rigid.append(ops.photometric_error(warped, target))
            pe_identity.append(ops.photometric_error(source, target))
        selection = ops.auto_select(torch.cat(pe_rigid, 1), torch.cat(pe_identity, 1))
        moving = (sample["dynamic_mask_gt"][None] > 0.5) & has_depth
        static = (~moving) & has_depth
        identity_min = torch.cat(pe_identity, 1).min(1, keepdim=True).values
        rigid_min = torch.cat(pe_rigid, 1).min(1, keepdim=True).values
        for name, mask in (("static", static), ("moving", moving)):
            if mask.any():
                sums[f"{name}_rigid"].append(float(rigid_min[mask].mean()))
                sums[f"{name}_identity"].append(float(identity_min[mask].mean()))
                sums[f"auto_mask_{name}"].append(float(selection.auto_mask[mask].mean()))
    summary = {name: statistics.fmean(values) if values else float("nan") for name, values in sums.items()}
    print(f"      {'pixels':<8} {'rigid warp error':>17} {'no-motion error':>16} {'kept by auto-mask':>18}")
    for name in ("static", "moving"):
        print(f"      {name:<8} {summary[name + '_rigid']:>17.4f} {summary[name + '_identity']:>16.4f} "
              f"{100 * summary['auto_mask_' + name]:>17.1f}%")
    ratio = summary["moving_rigid"] / summary["static_rigid"]
    print(f"      the true ego-motion explains static pixels {ratio:.1f}x better than moving cars")
    return summary


def networks(dataset: KittiOdometryDataset) -> dict:
    print("[3/4] networks (untrained, ResNet-18)")
    torch.manual_seed(0)
    depth_net, motion_net = DepthNet(18).eval(), MotionNet(18).eval()
    sample = dataset[0]
    target, source = sample["image"][None], sample["image_next"][None]
    with torch.inference_mode():
        disparities = depth_net(target)
        src_T_tgt, pose_vector, residuals = motion_net(target, source)
        latencies = []
        for _ in range(5):
            start = time.perf_counter()
            motion_net.ego_motion(target, source)
            latencies.append(time.perf_counter() - start)
    counts = {name: sum(p.numel() for p in net.parameters())
              for name, net in (("DepthNet", depth_net), ("MotionNet", motion_net))}
    print(f"      DepthNet {counts['DepthNet']:,} parameters; disparities {[tuple(d.shape) for d in disparities]}")
    print(f"      MotionNet {counts['MotionNet']:,} parameters; src_T_tgt {tuple(src_T_tgt.shape)}, "
          f"motion-field residuals {[tuple(r.shape) for r in residuals]}")
    latency_ms = 1e3 * statistics.median(latencies)
    print(f"      visual-odometry path: {latency_ms:.1f} ms per pair (median of 5, {torch.get_num_threads()} threads)")
    return {"parameters": counts, "vo_latency_ms": latency_ms}


def odometry(data_dir: Path, out: Path) -> dict:
    print("[4/4] odometry evaluation of a simulated noisy estimate")
    gt_path = data_dir / "poses" / "00.txt"
    w_T_c = np.asarray(geometry.read_trajectory(gt_path, "kitti").poses)
    next_T_current = np.asarray(geometry.relative_poses(w_T_c))
    generator = np.random.default_rng(0)
    noise = np.concatenate([generator.normal(0, 0.002, (len(next_T_current), 3)),
                            generator.normal(0, 0.02, (len(next_T_current), 3))], axis=1)
    noisy = np.asarray(geometry.compose_poses(geometry.pose_vector_to_matrix(noise), next_T_current))
    noisy[:, :3, 3] *= 0.7  # monocular estimates have an unknown scale: Sim(3) alignment recovers it
    estimate = np.asarray(geometry.chain_relative_poses(noisy))
    est_path = out / "estimate_00.txt"
    geometry.write_trajectory(est_path, estimate, "kitti")
    travelled = float(np.linalg.norm(np.diff(w_T_c[:, :3, 3], axis=0), axis=1).sum())
    lengths = [str(round(travelled * fraction)) for fraction in (0.25, 0.5, 0.75)]
    status = asanet_command(["eval-odometry", str(gt_path), str(est_path), "--align", "7dof", "--lengths", *lengths,
                             "--json", str(out / "odometry.json"), "--plot", str(out / "trajectory.png")])
    if status != 0:
        raise SystemExit(f"asanet eval-odometry failed with status {status}")
    return json.loads((out / "odometry.json").read_text())


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder (default runs/demo)")
    parser.add_argument("--frames", type=int, default=40, help="frames of the synthetic sequence (default 40)")
    parser.add_argument("--size", type=network_size, default=(320, 96),
                        help="WIDTHxHEIGHT, multiples of 32 and at least 64 (default 320x96)")
    args = parser.parse_args(argv)
    if args.frames < 3:
        parser.error("--frames must be at least 3 (a snippet is three frames)")
    args.out.mkdir(parents=True, exist_ok=True)
    data_dir = args.out / "synthetic"
    generate(data_dir, args.frames, args.size)
    dataset = KittiOdometryDataset(data_dir, size=args.size)
    report = {"view_synthesis": ground_truth_view_synthesis(dataset), "networks": networks(dataset),
              "odometry": odometry(data_dir, args.out)}
    # JSON has no NaN: undefined values (e.g. no moving pixel in the sequence) are written as null.
    write_json_atomic(args.out / "demo.json", report)
    print(f"done: {args.out / 'demo.json'}, {args.out / 'odometry.json'}, {args.out / 'trajectory.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
