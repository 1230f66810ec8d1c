"""Latency of ASANet's visual-odometry path against a plain Monodepth2 PoseNet (docs/evaluation.md, latency).

The VO path is MotionNet's ASANet encoder and ego-motion decoder on one 640x192 pair (batch 1),
under ``torch.inference_mode`` with 2 threads. The reference is a plain ResNet-18 PoseNet written
here (Monodepth2's pose encoder over the 6-channel stacked pair, then its pose decoder) run as
Monodepth2 runs it (eager, eval mode), measured in the same run, interleaved with the ASANet runs
so that load on the machine hits both alike. ASANet's VO path is timed eager, with conv+BN folded
and channels-last (``fuse_for_inference``), and compiled (``compile_for_inference``); the plain
PoseNet is compiled too, to show what the compiler alone buys. Every variant's output is checked
against its eager model before timing.

Each variant is timed in rounds: one call of every variant per round, in a rotating order; the
reported latency is the median over rounds, and the ratio is the median of the per-round ratios.

    PYTHONPATH=python .venv/bin/python benchmarks/bench_vo_latency.py [--rounds 30] [--json PATH]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import sys
import time
from typing import Callable

import torch
from torch import nn

from asanet._atomic import write_json_atomic
from asanet.networks import EgoMotionPath, MotionNet, compile_for_inference, fuse_for_inference

TARGET_RATIO = 1.3


# --- The reference: a plain Monodepth2 PoseNet, written independently of asanet.networks -----------

class PlainBasicBlock(nn.Module):
    def __init__(self, in_channels: int, planes: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = None
        if stride != 1 or in_channels != planes:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, planes, 1, stride, bias=False), nn.BatchNorm2d(planes)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(self.bn2(self.conv2(out)) + identity)


class PlainPoseNet(nn.Module):
    """Monodepth2's ``ResnetEncoder(18, num_input_images=2)`` + ``PoseDecoder`` (one pose)."""

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(6, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        layers, in_channels = [], 64
        for index, planes in enumerate((64, 128, 256, 512)):
            stride = 1 if index == 0 else 2
            layers.append(
                nn.Sequential(PlainBasicBlock(in_channels, planes, stride), PlainBasicBlock(planes, planes, 1))
            )
            in_channels = planes
        self.layers = nn.Sequential(*layers)
        self.squeeze = nn.Conv2d(512, 256, 1)
        self.pose0 = nn.Conv2d(256, 256, 3, 1, 1)
        self.pose1 = nn.Conv2d(256, 256, 3, 1, 1)
        self.pose2 = nn.Conv2d(256, 6, 1)

    def forward(self, target: torch.Tensor, source: torch.Tensor) -> torch.Tensor:
        x = (torch.cat([target, source], dim=1) - 0.45) / 0.225
        x = self.layers(self.maxpool(torch.relu(self.bn1(self.conv1(x)))))
        x = torch.relu(self.pose1(torch.relu(self.pose0(torch.relu(self.squeeze(x))))))
        return 0.01 * self.pose2(x).mean(dim=(2, 3))


def randomise_batch_norm(model: nn.Module) -> None:
    """Non-trivial running statistics, so that folding BatchNorm is really exercised."""
    generator = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, nn.BatchNorm2d):
                module.running_mean.copy_(0.1 * torch.randn(module.num_features, generator=generator))
                module.running_var.copy_(0.5 + torch.rand(module.num_features, generator=generator))


def check_outputs_agree(variants: dict[str, Callable[[], torch.Tensor]]) -> None:
    """Every variant must give its eager model's pose vector (this also runs any compilation)."""
    with torch.inference_mode():
        outputs = {name: run() for name, run in variants.items()}
    for name, output in outputs.items():
        reference = outputs["plain_posenet" if name.startswith("plain") else "asanet_vo_eager"]
        if not torch.allclose(output, reference, rtol=1e-3, atol=1e-6):
            difference = (output - reference).abs().max().item()
            raise RuntimeError(f"{name} disagrees with its eager model (max abs difference {difference:.3g})")


# --- Timing -------------------------------------------------------------------------------------

def time_rounds(variants: dict[str, Callable[[], object]], rounds: int, warmup: int) -> dict[str, list[float]]:
    """Calls every variant once per round (rotating the order) and returns seconds per call."""
    names = list(variants)
    with torch.inference_mode():
        for _ in range(warmup):
            for name in names:
                variants[name]()
        times: dict[str, list[float]] = {name: [] for name in names}
        for round_index in range(rounds):
            shift = round_index % len(names)
            for name in names[shift:] + names[:shift]:
                start = time.perf_counter()
                variants[name]()
                times[name].append(time.perf_counter() - start)
    return times


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=30, help="timed rounds (default 30)")
    parser.add_argument("--warmup", type=int, default=3, help="untimed rounds first (default 3)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--height", type=int, default=192)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--no-compile", action="store_true",
                        help="skip the torch.compile variants (each compiles for about a minute)")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.warmup < 0 or args.threads < 1:
        parser.error("--rounds and --threads must be positive, --warmup non-negative")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    generator = torch.Generator().manual_seed(0)
    target = torch.rand(1, 3, args.height, args.width, generator=generator)
    source = torch.rand(1, 3, args.height, args.width, generator=generator)
    target_cl = target.contiguous(memory_format=torch.channels_last)
    source_cl = source.contiguous(memory_format=torch.channels_last)

    plain = PlainPoseNet().eval()
    motion_net = MotionNet(18).eval()
    randomise_batch_norm(plain)
    randomise_batch_norm(motion_net)
    vo_path = EgoMotionPath(motion_net).eval()
    asanet_fused = fuse_for_inference(vo_path)  # conv+BN folded, channels-last

    # Reference first, then the plain PoseNet under the same compiler (so the speed-up that is
    # the compiler's own is visible), then ASANet's VO path in each form.
    variants = {
        "plain_posenet": lambda: plain(target, source),
        "asanet_vo_eager": lambda: vo_path(target, source)[1],
        "asanet_vo_fused": lambda: asanet_fused(target_cl, source_cl)[1],
    }
    if not args.no_compile:
        plain_compiled = torch.compile(copy.deepcopy(plain), options={"freezing": True})
        asanet_compiled = compile_for_inference(vo_path)
        variants["plain_posenet_compiled"] = lambda: plain_compiled(target_cl, source_cl)
        variants["asanet_vo_compiled"] = lambda: asanet_compiled(target_cl, source_cl)[1]
    check_outputs_agree(variants)
    load_before = os.getloadavg()[0]
    times = time_rounds(variants, args.rounds, args.warmup)
    load_after = os.getloadavg()[0]
    medians_ms = {name: 1e3 * statistics.median(values) for name, values in times.items()}
    ratios = {
        name: statistics.median(a / b for a, b in zip(times[name], times["plain_posenet"]))
        for name in times if name != "plain_posenet"
    }
    asanet_names = [name for name in ratios if name.startswith("asanet")]

    print(f"VO latency, {args.width}x{args.height}, batch 1, {args.threads} threads, inference mode, "
          f"median of {args.rounds} interleaved rounds (1-min load average {load_before:.1f} before, "
          f"{load_after:.1f} after, on {os.cpu_count()} CPUs)")
    for name, value in medians_ms.items():
        ratio = "" if name == "plain_posenet" else f"   {ratios[name]:.2f}x plain PoseNet"
        print(f"  {name:<24} {value:8.1f} ms{ratio}")
    best = min(asanet_names, key=ratios.get)
    verdict = "meets" if ratios[best] <= TARGET_RATIO else "misses"
    print(f"  best ASANet VO: {best} at {ratios[best]:.2f}x the eager plain PoseNet ({verdict} the "
          f"{TARGET_RATIO}x target)")
    if "plain_posenet_compiled" in times:
        same_treatment = statistics.median(
            a / b for a, b in zip(times["asanet_vo_compiled"], times["plain_posenet_compiled"])
        )
        ratios_same_treatment = {"asanet_vo_compiled/plain_posenet_compiled": same_treatment}
        print(f"  both compiled: ASANet VO at {same_treatment:.2f}x the plain PoseNet "
              "(the encoder's two paths cost this much when both get the same compiler)")
    else:
        ratios_same_treatment = {}
    payload = {
        "benchmark": "vo_latency",
        "image_size": [args.height, args.width],
        "batch": 1,
        "threads": args.threads,
        "rounds": args.rounds,
        "median_ms": medians_ms,
        "ratio_to_plain_posenet": ratios,
        "ratio_same_treatment": ratios_same_treatment,
        "best_asanet_variant": best,
        "target_ratio": TARGET_RATIO,
        "meets_target": ratios[best] <= TARGET_RATIO,
        "load_average_before_after": [load_before, load_after],
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
    }
    print(json.dumps(payload))
    if args.json:
        write_json_atomic(args.json, payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
