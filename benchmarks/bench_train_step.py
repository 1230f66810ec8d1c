"""One training step, native operators against the pure-PyTorch references, and against a plain loop.

For each size (160x64, the demo size, and 640x192, the paper's), batch 4, 3 frames, 2 sources,
4 scales, 2 threads, medians of interleaved repeats:

- ``step (native)`` / ``step (reference)``: the phase-3 step of :mod:`asanet.train` (networks,
  objective, backward, Adam) with the fused ops or with :mod:`asanet.ops.reference`;
- ``loss (native)`` / ``loss (reference)``: the objective's forward and backward alone, on fixed
  network outputs;
- ``networks``: DepthNet on 3B frames and MotionNet on 2B pairs, forward and backward alone;
- ``phase-1 step`` against ``plain phase-1 loop``: the trainer's phase-1 step (one DepthNet
  batch of 3B, one MotionNet batch of 2B without the motion-field decoder, channels-last, fused
  ops, fused Adam) against what one writes by hand over the same networks (a DepthNet call per
  frame, a MotionNet call per pair, contiguous tensors, the reference ops, ``torch.optim.Adam``);
  ``phase-1 step bf16`` is the trainer's step with ``model.precision: bfloat16`` (the networks
  under bfloat16 autocast; fast where the CPU has AMX or AVX-512 BF16). The summary names the
  one the ``small`` configuration runs here (its ``model.precision: auto``).

Peak memory of the steps is the resident-set high-water mark of one call (benchmarks/measure.py),
measured before the timings.

    PYTHONPATH=python .venv/bin/python benchmarks/bench_train_step.py [--repeats 5] [--sizes 160x64]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from asanet import ops  # noqa: E402
from asanet.losses import Objective, ObjectiveConfig  # noqa: E402
from asanet.networks.system import DepthMotionSystem, resolve_precision, run_networks  # noqa: E402
from asanet.train.config import OptimConfig, load_config  # noqa: E402
from asanet.train.trainer import adam_optimizer  # noqa: E402
from measure import (  # noqa: E402
    enable_memory_measurement,
    interleaved_median_peak_bytes,
    interleaved_median_seconds,
    machine_description,
    machine_line,
    use_steady_state_heap,
    write_json_atomically,
)

BATCH = 4


def make_batch(width: int, height: int, seed: int = 0) -> dict:
    generator = torch.Generator().manual_seed(seed)
    images = {
        key: torch.rand(BATCH, 3, height, width, generator=generator) for key in ("image_prev", "image", "image_next")
    }
    K = torch.tensor([[0.58 * width, 0, width / 2 - 0.5], [0, 1.92 * height, height / 2 - 0.5], [0, 0, 1]])
    return {**images, "K": K}


class StepCase:
    """A system, its optimiser and an objective with one set of operators.

    ``plain``: what one writes by hand (contiguous tensors, ``torch.optim.Adam`` with its
    defaults) instead of the trainer's (channels-last, :func:`asanet.train.trainer.adam_optimizer`).
    """

    def __init__(self, operators, plain: bool = False, precision: str = "float32") -> None:
        torch.manual_seed(0)
        self.system = DepthMotionSystem(channels_last=not plain, precision=precision)
        if plain:
            self.optimizer = torch.optim.Adam(self.system.parameters(), lr=1e-6)
        else:
            self.optimizer = adam_optimizer(self.system, OptimConfig(learning_rate=1e-6))
        self.objective = Objective(ObjectiveConfig(), operators=operators)

    def step(self, batch: dict, phase: int) -> None:
        self.system.configure_phase(phase)
        outputs = run_networks(self.system, batch, phase, augmented=False)
        result = self.objective.of_batch(phase, batch, outputs)
        self.optimizer.zero_grad(set_to_none=True)
        result.loss.backward()
        self.optimizer.step()


def fixed_outputs(case: StepCase, batch: dict):
    """Network outputs of phase 3 as leaf tensors (for timing the objective alone)."""
    case.system.configure_phase(3)
    with torch.no_grad():
        outputs = run_networks(case.system, batch, 3, augmented=False)

    def leaf(tensor):
        return tensor.detach().contiguous().requires_grad_()

    outputs.target_disparities = [leaf(d) for d in outputs.target_disparities]
    outputs.source_disparities = [[leaf(d) for d in per] for per in outputs.source_disparities]
    outputs.src_T_tgt = [leaf(t) for t in outputs.src_T_tgt]
    outputs.motion_residuals = [[leaf(r) for r in per] for per in outputs.motion_residuals]
    return outputs


def loss_only(objective: Objective, batch: dict, outputs) -> None:
    objective.of_batch(3, batch, outputs).loss.backward()


def networks_only(case: StepCase, batch: dict) -> None:
    case.system.configure_phase(3)
    outputs = run_networks(case.system, batch, 3, augmented=False)
    total = sum(d.mean() for d in outputs.target_disparities)
    total = total + sum(d.mean() for per in outputs.source_disparities for d in per)
    total = (
        total + sum(t.sum() for t in outputs.src_T_tgt) + sum(r.mean() for per in outputs.motion_residuals for r in per)
    )
    total.backward()


def plain_phase_one_step(case: StepCase, batch: dict) -> None:
    """A hand-written phase-1 step over the same networks: one call per frame and per pair."""
    system, objective = case.system, case.objective
    system.configure_phase(1)
    depth_net, motion_net = system.depth_net, system.motion_net
    target, previous, following = batch["image"], batch["image_prev"], batch["image_next"]
    target_disparities = depth_net(target)
    source_disparities = [depth_net(previous), depth_net(following)]
    previous_T_target, _, _ = motion_net(target, previous)
    following_T_target, _, _ = motion_net(target, following)
    result = objective(
        1,
        target,
        [previous, following],
        batch["K"],
        target_disparities,
        source_disparities,
        [previous_T_target, following_T_target],
    )
    case.optimizer.zero_grad(set_to_none=True)
    result.loss.backward()
    case.optimizer.step()


def size_cases(width: int, height: int) -> dict:
    """The batch and the step cases of one size."""
    batch = make_batch(width, height)
    native = StepCase(ops)
    return {"batch": batch, "native": native, "reference": StepCase(ops.reference),
            "plain": StepCase(ops.reference, plain=True), "mixed": StepCase(ops, precision="bfloat16"),
            "outputs": fixed_outputs(native, batch)}


def measure_size(width: int, height: int, repeats: int, case: dict) -> list[dict]:
    batch, native, reference, outputs = case["batch"], case["native"], case["reference"], case["outputs"]
    timings = interleaved_median_seconds(
        {
            "step (native)": lambda: native.step(batch, 3),
            "step (reference)": lambda: reference.step(batch, 3),
            "loss (native)": lambda: loss_only(native.objective, batch, outputs),
            "loss (reference)": lambda: loss_only(reference.objective, batch, outputs),
            "networks": lambda: networks_only(native, batch),
            "phase-1 step": lambda: native.step(batch, 1),
            "phase-1 step bf16": lambda: case["mixed"].step(batch, 1),
            "plain phase-1 loop": lambda: plain_phase_one_step(case["plain"], batch),
        },
        repeats=repeats,
        warmup=1,
    )
    return [{"size": f"{width}x{height}", "case": name, **value} for name, value in timings.items()]


def step_peak_memory(case: dict) -> dict:
    """Peak memory of the native and the reference phase-3 step (measure.py: before any timing,
    with the memory measurement enabled from the first tensor on), after a call of each."""
    steps = {"step (native)": lambda: case["native"].step(case["batch"], 3),
             "step (reference)": lambda: case["reference"].step(case["batch"], 3)}
    for step in steps.values():
        step()
    return interleaved_median_peak_bytes(steps, repeats=3)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sizes", nargs="+", default=["160x64", "640x192"])
    parser.add_argument("--no-memory", action="store_true", help="skip the peak-memory measurement")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args()
    torch.set_num_threads(2)
    if not args.no_memory:
        enable_memory_measurement()  # before the first tensor (measure.py)
    sizes = [(text, *(int(v) for v in text.lower().split("x"))) for text in args.sizes]
    cases = {text: size_cases(width, height) for text, width, height in sizes}
    memory = {} if args.no_memory else {text: step_peak_memory(case) for text, case in cases.items()}
    use_steady_state_heap()
    results = []
    for text, width, height in sizes:
        results.extend(measure_size(width, height, args.repeats, cases[text]))
    machine = machine_description()
    print(machine_line(machine))
    print(f"{'size':>8}  {'case':<20} {'median s':>9} {'min s':>7} {'max s':>7}")
    for row in results:
        print(f"{row['size']:>8}  {row['case']:<20} {row['median_s']:9.3f} {row['min_s']:7.3f} {row['max_s']:7.3f}")
    print()
    small_precision = resolve_precision(load_config("small").model.precision, torch.device("cpu"))
    small_case = {"float32": "phase-1 step", "bfloat16": "phase-1 step bf16"}[small_precision]
    for text in args.sizes:
        by_case = {row["case"]: row["median_s"] for row in results if row["size"] == text}
        loss_speedup = by_case["loss (reference)"] / by_case["loss (native)"]
        share = by_case["loss (native)"] / by_case["step (native)"]
        plain_speedup = by_case["plain phase-1 loop"] / by_case["phase-1 step"]
        mixed_speedup = by_case["plain phase-1 loop"] / by_case["phase-1 step bf16"]
        small_speedup = by_case["plain phase-1 loop"] / by_case[small_case]
        step_speedup = by_case["step (reference)"] / by_case["step (native)"]
        line = (
            f"{text}: loss part {loss_speedup:.1f}x faster native (target 5x), {100 * share:.0f} % of the native "
            f"step (target <= 15 %); phase-3 step {step_speedup:.2f}x; phase-1 step {plain_speedup:.2f}x the plain "
            f"loop float32, {mixed_speedup:.2f}x bfloat16; the small configuration's (precision auto: "
            f"{small_precision} on this CPU) {small_speedup:.2f}x (target 2x)"
        )
        if text in memory and None not in memory[text].values():
            peaks = memory[text]
            line += (
                f"; peak memory native {peaks['step (native)'] / 2**20:.0f} MiB, reference "
                f"{peaks['step (reference)'] / 2**20:.0f} MiB"
            )
        print(line)
    if args.json:
        write_json_atomically(args.json, {"timings": results, "peak_memory_bytes": memory, "machine": machine})
    return 0


if __name__ == "__main__":
    sys.exit(main())
