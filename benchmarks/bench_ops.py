"""Fused operators vs their pure-PyTorch references (docs/operators.md), forward and forward + backward.

    PYTHONPATH=python python benchmarks/bench_ops.py [--repeats 7] [--json results.json] [--only NAME]

Shapes: B = 4 target frames, S = 2 sources, 640x192, float32, 2 threads. The sources are stacked
along the batch (B*S = 8 warps, pair b*S + s), as a training step does. "photometric path" is one training
step's view-synthesis objective at one scale (photometric_path.py beside this file, which the
compile test runs too): warp of [image, source depth] (C = 4) with a global pose,
photometric error of the warped and of the unwarped (identity) sources, the geometric error
|z - D'| / (z + D') (paper eq. 5), auto-select, then the backward pass.
The "(train)" rows are shaped as a training step uses them, at 640x192 and at 160x64 (the demo
size, where per-call overheads show): the image is data (no gradient), the source depth, the
target depth and the pose get gradients, and the warp takes (image, source depth) as two parts
and gives the geometric error with the samples (inverse_warp_geometric, as asanet.losses.Objective
calls it); the reference concatenates the parts and computes the error from z and the sampled
depth, as a PyTorch user would.
Peak memory is measured first (the resident-memory high-water mark of one call, native and
reference in alternation, median over three calls of each; measure.py), the timings afterwards,
on a steady-state heap (measure.use_steady_state_heap).
Each line prints the median time of the native op and of the reference, measured in alternation
in the same run, their ratio, and the peak memory each made resident; the CPU, ATen's CPU
capability and oneDNN's ISA head the table (``ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2``
set for the process holds for the native ops and the composite alike).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from asanet import ops  # noqa: E402
from asanet.geometry import so3_exp  # noqa: E402
from asanet.ops import reference  # noqa: E402
from measure import (  # noqa: E402
    enable_memory_measurement,
    interleaved_median_peak_bytes,
    interleaved_median_seconds,
    machine_description,
    machine_line,
    use_steady_state_heap,
    write_json_atomically,
)
from photometric_path import view_synthesis_objective  # noqa: E402

BATCH, SOURCES, HEIGHT, WIDTH = 4, 2, 192, 640
#: (height, width) of the training-shaped rows: the training size and the demo size.
TRAINING_SIZES = ((192, 640), (64, 160))


def make_inputs(generator: torch.Generator, height: int = HEIGHT, width: int = WIDTH) -> dict:
    pairs = BATCH * SOURCES
    K = torch.tensor([[0.58 * width, 0, 0.5 * width - 0.5], [0, 1.92 * height, 0.5 * height - 0.5], [0, 0, 1]])
    rotation = so3_exp(0.01 * torch.randn(pairs, 3, generator=generator))
    translation = torch.tensor([0.02, 0.01, 1.0]) * torch.randn(pairs, 3, generator=generator)
    return {
        "target": torch.rand(pairs, 3, height, width, generator=generator),
        "sources": torch.rand(pairs, 3, height, width, generator=generator),
        "source_depth": 1 + 30 * torch.rand(pairs, 1, height, width, generator=generator),
        "target_depth": 1 + 30 * torch.rand(pairs, 1, height, width, generator=generator),
        "K": K,
        "src_T_tgt": torch.cat([rotation, translation[:, :, None]], 2),
        "errors": [torch.rand(BATCH, SOURCES, height, width, generator=generator) for _ in range(3)],
    }


def fresh_leaf(tensor: torch.Tensor, requires_grad: bool) -> torch.Tensor:
    """A new leaf sharing ``tensor``'s memory (no copy is timed), so each run starts with no ``.grad``."""
    return tensor.detach().requires_grad_(requires_grad)


def photometric_path(implementation, inputs: dict, backward: bool, training: bool = False) -> torch.Tensor:
    """The view-synthesis objective; ``training``: shaped as a training step (see the module docstring)."""
    loss = view_synthesis_objective(
        implementation, fresh_leaf(inputs["sources"], backward and not training),
        fresh_leaf(inputs["source_depth"], backward and training), inputs["target"],
        fresh_leaf(inputs["target_depth"], backward), inputs["K"], fresh_leaf(inputs["src_T_tgt"], backward),
        sources=SOURCES, separate_depth=training,
    )
    if backward:
        loss.backward()
    return loss


def training_cases(inputs: dict):
    """(name, function(implementation, backward)) of the training-shaped computations."""

    def warp(implementation, backward):
        src = (inputs["sources"], fresh_leaf(inputs["source_depth"], backward))
        depth = fresh_leaf(inputs["target_depth"], backward)
        pose = fresh_leaf(inputs["src_T_tgt"], backward)
        (image, sampled_depth), coords, z, _ = implementation.inverse_warp(src, depth, inputs["K"], pose)
        if backward:
            (image.sum() + sampled_depth.sum() + z.sum()).backward()
        return image

    return [
        ("inverse_warp (train)", warp),
        ("photometric path (train)",
         lambda implementation, backward: photometric_path(implementation, inputs, backward, training=True)),
    ]


def cases(inputs: dict):
    """(name, function(implementation, backward)) for each benchmarked computation."""

    def warp(implementation, backward):
        src = torch.cat([inputs["sources"], inputs["source_depth"]], 1).requires_grad_(backward)
        depth = fresh_leaf(inputs["target_depth"], backward)
        pose = fresh_leaf(inputs["src_T_tgt"], backward)
        warped, coords, z, _ = implementation.inverse_warp(src, depth, inputs["K"], pose)
        if backward:
            (warped.sum() + z.sum()).backward()
        return warped

    def ssim(implementation, backward):
        x = fresh_leaf(inputs["sources"], backward)
        y = fresh_leaf(inputs["target"], backward)
        result = implementation.ssim(x, y)
        if backward:
            result.sum().backward()
        return result

    def photometric_error(implementation, backward):
        pred = fresh_leaf(inputs["sources"], backward)
        result = implementation.photometric_error(pred, inputs["target"])
        if backward:
            result.sum().backward()
        return result

    def geometric_error(implementation, backward):
        z = fresh_leaf(inputs["target_depth"], backward)
        sampled = fresh_leaf(inputs["source_depth"], backward)
        result = implementation.geometric_error(z, sampled)
        if backward:
            result.sum().backward()
        return result

    def auto_select(implementation, backward):
        pe_rigid, pe_identity, ge_rigid = (fresh_leaf(e, backward) for e in inputs["errors"])
        selection = implementation.auto_select(pe_rigid, pe_identity.detach(), ge_rigid=ge_rigid)
        if backward:
            (selection.pe.sum() + selection.ge.sum()).backward()
        return selection.pe

    return [
        ("inverse_warp", warp),
        ("ssim", ssim),
        ("photometric_error", photometric_error),
        ("geometric_error", geometric_error),
        ("auto_select", auto_select),
        ("photometric path", lambda implementation, backward: photometric_path(implementation, inputs, backward)),
    ]


def variants_of(selected):
    """(row, {"native": function, "reference": function}) for each computation and pass."""
    for (height, width), name, function in selected:
        for backward in (False, True):
            row = {"computation": name, "size": f"{width}x{height}",
                   "pass": "forward+backward" if backward else "forward"}
            variants = {}
            for label, implementation in (("native", ops), ("reference", reference)):
                def run(function=function, implementation=implementation, backward=backward):
                    return function(implementation, backward)

                variants[label] = run
            yield row, variants


def measure_peak_memory(runs) -> None:
    """Sets ``row[label]["peak_bytes"]`` for each run, before any timing, with the memory
    measurement enabled from the first tensor on: every block above 64 KiB is then a mapping of
    its own (measure.py), so the high-water mark of a call is the most memory it held at one
    time. Two calls of each first (thread pools, kernel tables), then three in alternation."""
    for row, variants in runs:
        for function in variants.values():
            function()
            function()
        for label, peak in interleaved_median_peak_bytes(variants, repeats=3).items():
            row[label] = {"peak_bytes": peak}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per measurement (median reported)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", help="also write the results to this JSON file")
    parser.add_argument("--only", action="append", metavar="COMPUTATION",
                        help="measure only this computation (repeatable), e.g. --only auto_select")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    torch.set_num_threads(args.threads)
    enable_memory_measurement()  # before the first tensor: see measure_peak_memory
    selected = []  # (size, name, function)
    for height, width in TRAINING_SIZES:
        inputs = make_inputs(torch.Generator().manual_seed(0), height, width)
        if (height, width) == (HEIGHT, WIDTH):
            selected += [((height, width), name, function) for name, function in cases(inputs)]
        selected += [((height, width), name, function) for name, function in training_cases(inputs)]
    if args.only:
        known = sorted({name for _, name, _ in selected})
        unknown = sorted(set(args.only) - set(known))
        if unknown:
            parser.error(f"--only: unknown computation(s) {unknown}; choose from {known}")
        selected = [case for case in selected if case[1] in args.only]
    runs = list(variants_of(selected))
    measure_peak_memory(runs)
    use_steady_state_heap()
    results = []
    for row, variants in runs:
        for label, timing in interleaved_median_seconds(variants, args.repeats).items():
            row[label].update(timing)
        row["speedup"] = row["reference"]["median_s"] / row["native"]["median_s"]
        results.append(row)
    machine = machine_description()
    print(f"B={BATCH} S={SOURCES} float32, {args.threads} threads, median of {args.repeats}; "
          "both sides in this process, so under the same ATen capability")
    print(machine_line(machine))
    header = (f"{'computation':<26} {'size':<8} {'pass':<16} {'native ms':>10} {'reference ms':>13} {'speed-up':>9} "
              f"{'native MB':>10} {'reference MB':>13} {'memory':>7}")
    print(header)
    print("-" * len(header))
    for row in results:
        peaks = row["native"]["peak_bytes"], row["reference"]["peak_bytes"]
        row["memory_ratio"] = peaks[0] / peaks[1] if None not in peaks and peaks[1] else None
        memory = "n/a" if row["memory_ratio"] is None else f"{row['memory_ratio']:.2f}"
        print(
            f"{row['computation']:<26} {row['size']:<8} {row['pass']:<16} {1e3 * row['native']['median_s']:>10.1f} "
            f"{1e3 * row['reference']['median_s']:>13.1f} {row['speedup']:>8.1f}x "
            f"{(peaks[0] or 0) / 2**20:>10.1f} {(peaks[1] or 0) / 2**20:>13.1f} {memory:>7}"
        )
    if args.json:
        write_json_atomically(args.json, {
            "shape": {"batch": BATCH, "sources": SOURCES, "dtype": "float32",
                      "sizes": [f"{width}x{height}" for height, width in TRAINING_SIZES]},
            "threads": args.threads,
            "torch": torch.__version__,
            "machine": machine,
            "results": results,
        })
    return 0


if __name__ == "__main__":
    sys.exit(main())
