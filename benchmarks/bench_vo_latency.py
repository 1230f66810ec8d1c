"""Latency of ASANet's visual-odometry path against a plain Monodepth2 PoseNet (docs/evaluation.md, latency).

The VO path is what ``asanet odometry`` and ``asanet eval-odometry`` run:
:meth:`asanet.eval.InferenceModel.relative_motion` on one 640x192 pair (batch 1), i.e. MotionNet's
ASANet encoder and ego-motion decoder as a :class:`asanet.networks.PackedEgoMotionPath` (BatchNorm
folded, oneDNN-prepacked weights, the computation VO leaves unused skipped), float32, under
``torch.inference_mode`` with 2 threads. Beside it, ``motion_net_ego_motion`` is the training
network's own ``MotionNet.ego_motion`` (eager, eval mode, channels-last: what the exported
``vo.pt2`` traces). The reference is a plain ResNet-18 PoseNet written here (Monodepth2's pose
encoder over the 6-channel stacked pair, then its pose decoder) run as Monodepth2 runs it (eager,
eval mode), measured in the same run, interleaved with the ASANet runs so that load on the machine
hits both alike.

Each variant is timed in rounds: one call of every variant per round, in a rotating order; the
reported latency is the median over rounds, and the ratio is the median of the per-round ratios.
The CPU, ATen's CPU capability and oneDNN's ISA are printed with the ratios; both sides run in
this one process, so ``ATEN_CPU_CAPABILITY`` / ``ONEDNN_MAX_CPU_ISA`` set for it hold for both.

    ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 \\
        PYTHONPATH=python .venv/bin/python benchmarks/bench_vo_latency.py [--rounds 30] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Callable

import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from asanet._atomic import write_json_atomic  # noqa: E402
from asanet.eval import InferenceModel  # noqa: E402
from measure import machine_description, machine_line  # noqa: E402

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


def parse_arguments(argv) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=30, help="timed rounds (default 30)")
    parser.add_argument("--warmup", type=int, default=3, help="untimed rounds first (default 3)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--height", type=int, default=192)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.warmup < 0 or args.threads < 1:
        parser.error("--rounds and --threads must be positive, --warmup non-negative")
    return args


def report(args: argparse.Namespace, times: dict[str, list[float]], load: tuple[float, float],
           machine: dict) -> dict:
    """Prints the medians and the ratios with the machine they were measured on; returns the JSON payload."""
    medians_ms = {name: 1e3 * statistics.median(values) for name, values in times.items()}
    ratios = {
        name: statistics.median(a / b for a, b in zip(values, times["plain_posenet"]))
        for name, values in times.items() if name != "plain_posenet"
    }
    ratio = ratios["asanet_vo"]
    print(f"VO latency, {args.width}x{args.height}, batch 1, inference mode, median of {args.rounds} "
          f"interleaved rounds (1-min load average {load[0]:.1f} before, {load[1]:.1f} after)")
    print(f"  {machine_line(machine)}")
    for name, value in medians_ms.items():
        suffix = "" if name == "plain_posenet" else f"   {ratios[name]:.2f}x plain PoseNet"
        print(f"  {name:<24} {value:8.1f} ms{suffix}")
    verdict = "meets" if ratio <= TARGET_RATIO else "misses"
    print(f"  ASANet's VO path at {ratio:.2f}x the eager plain PoseNet ({verdict} the {TARGET_RATIO}x target; "
          f"ATen {machine['aten_cpu_capability']}, oneDNN {machine['onednn_isa']}, {machine['cpu']})")
    return {
        "benchmark": "vo_latency",
        "image_size": [args.height, args.width],
        "batch": 1,
        "threads": args.threads,
        "rounds": args.rounds,
        "median_ms": medians_ms,
        "ratio_to_plain_posenet": ratio,
        "ratios_to_plain_posenet": ratios,
        "target_ratio": TARGET_RATIO,
        "meets_target": ratio <= TARGET_RATIO,
        "load_average_before_after": list(load),
        "machine": machine,
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
    }


def main(argv=None) -> int:
    args = parse_arguments(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    earlier = torch.rand(1, 3, args.height, args.width, generator=generator)
    later = torch.rand(1, 3, args.height, args.width, generator=generator)

    plain = PlainPoseNet().eval()
    model = InferenceModel.untrained(size=(args.width, args.height))
    randomise_batch_norm(plain)
    randomise_batch_norm(model.system.motion_net)
    motion_net = model.system.motion_net
    earlier_channels_last, later_channels_last = (x.contiguous(memory_format=torch.channels_last)
                                                  for x in (earlier, later))
    variants = {
        "plain_posenet": lambda: plain(earlier, later),
        "asanet_vo": lambda: model.relative_motion(earlier, later),
        "motion_net_ego_motion": lambda: motion_net.ego_motion(earlier_channels_last, later_channels_last),
    }
    machine = machine_description()
    load_before = os.getloadavg()[0]
    times = time_rounds(variants, args.rounds, args.warmup)
    payload = report(args, times, (load_before, os.getloadavg()[0]), machine)
    print(json.dumps(payload))
    if args.json:
        write_json_atomic(args.json, payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
