"""Leak check of the fused operators: many forward+backward calls each, resident memory flat.

    PYTHONPATH=python .venv/bin/python scripts/leak_check.py                 # 10,000 calls per op
    PYTHONPATH=python .venv/bin/python scripts/leak_check.py --calls 500 --json leak.json

Each operator (and its backward) runs ``--warmup`` times first, so that the allocator, torch's
caches and the dispatcher reach their steady state; then ``--calls`` times more. The resident
set size (``/proc/self/statm``, resident pages times the page size) is read before and after
those calls, and the growth must stay below ``--bound-mib``. The inputs are chosen so that
leaking any one output or gradient per call (>= 24 KiB) would grow the process by more than the
bound within 500 calls. Exit status 1 if any operator grows more.

Imported by ``tests/scripts/test_leak_check.py``, which runs a short version in the test suite.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
from typing import Callable

import torch

#: Default growth bound per operator: 10,000 calls leaking 400 bytes each would exceed it.
DEFAULT_BOUND_MIB = 4.0
PAGE_BYTES = os.sysconf("SC_PAGE_SIZE")


def resident_bytes() -> int:
    """The process's resident set size (``/proc/self/statm``, field 2, in pages)."""
    with open("/proc/self/statm", encoding="ascii") as statm:
        return int(statm.read().split()[1]) * PAGE_BYTES


def operator_calls(height: int = 48, width: int = 64) -> dict[str, Callable[[], None]]:
    """One forward+backward of each fused operator per call (float32, fixed inputs)."""
    from asanet import ops

    generator = torch.Generator().manual_seed(0)

    def rand(*shape):
        return torch.rand(*shape, generator=generator)

    image, target = rand(2, 3, height, width), rand(2, 3, height, width)
    depth = 1 + 5 * rand(2, 1, height, width)
    K = torch.tensor([[0.6 * width, 0, width / 2], [0, 1.9 * height, height / 2], [0, 0, 1]])
    pose = torch.eye(4)[:3].repeat(2, 1, 1)
    pose[:, :, 3] = torch.tensor([0.05, -0.02, 0.1])
    per_pixel = pose[:, None, None].expand(2, height, width, 3, 4).contiguous()
    errors = [rand(2, 2, height, width) for _ in range(5)]

    def backward(*outputs: torch.Tensor) -> None:
        sum(output.sum() for output in outputs if output is not None and output.requires_grad).backward()

    def warp(src_T_tgt, padding_mode):
        def call():
            src = torch.cat([image, depth], 1).requires_grad_()
            target_depth = depth.clone().requires_grad_()
            result = ops.inverse_warp(src, target_depth, K, src_T_tgt.clone().requires_grad_(), padding_mode)
            backward(result.warped, result.coords, result.z)

        return call

    def pair(function):
        def call():
            first, second = image.clone().requires_grad_(), target.clone().requires_grad_()
            backward(function(first, second))

        return call

    def geometric():
        z, sampled = depth.clone().requires_grad_(), (depth + 0.5).clone().requires_grad_()
        backward(ops.geometric_error(z, sampled))

    def selection():
        pe_rigid, pe_identity, pe_dynamic, ge_rigid, ge_dynamic = (e.clone() for e in errors)
        inputs = [t.requires_grad_() for t in (pe_rigid, pe_dynamic, ge_rigid, ge_dynamic)]
        result = ops.auto_select(inputs[0], pe_identity, *inputs[1:])
        backward(result.pe, result.ge)

    return {
        "inverse_warp (global, border)": warp(pose, "border"),
        "inverse_warp (per-pixel, zeros)": warp(per_pixel, "zeros"),
        "ssim": pair(ops.ssim),
        "photometric_error": pair(ops.photometric_error),
        "geometric_error": geometric,
        "auto_select": selection,
    }


def check_operator(call: Callable[[], None], calls: int, warmup: int) -> dict:
    """RSS before and after ``calls`` calls (after ``warmup`` calls), in bytes."""
    for _ in range(warmup):
        call()
    gc.collect()
    before = resident_bytes()
    for _ in range(calls):
        call()
    gc.collect()
    after = resident_bytes()
    return {"calls": calls, "rss_before": before, "rss_after": after, "growth": after - before}


def run(calls: int, warmup: int, bound_mib: float, threads: int = 2, size: tuple[int, int] = (48, 64)) -> list[dict]:
    """Checks every operator on ``size = (height, width)`` inputs; each record also holds ``bound`` and ``ok``."""
    torch.set_num_threads(threads)
    records = []
    for name, call in operator_calls(*size).items():
        record = {"op": name, **check_operator(call, calls, warmup), "bound": int(bound_mib * 2**20)}
        record["ok"] = record["growth"] <= record["bound"]
        records.append(record)
    return records


def format_record(record: dict) -> str:
    mib = 2**20
    verdict = "ok" if record["ok"] else f"LEAK? grew more than {record['bound'] / mib:.1f} MiB"
    return (f"{record['op']:<34} {record['calls']:>6} calls  RSS {record['rss_before'] / mib:8.1f} -> "
            f"{record['rss_after'] / mib:8.1f} MiB  growth {record['growth'] / mib:+7.2f} MiB  {verdict}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=10_000, help="forward+backward calls per operator")
    parser.add_argument("--warmup", type=int, default=200, help="calls before the first reading")
    parser.add_argument("--bound-mib", type=float, default=DEFAULT_BOUND_MIB, help="largest growth allowed")
    parser.add_argument("--json", help="also write the records to this file")
    args = parser.parse_args(argv)
    records = run(args.calls, args.warmup, args.bound_mib)
    for record in records:
        print(format_record(record))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(records, handle, indent=2)
    return 0 if all(record["ok"] for record in records) else 1


if __name__ == "__main__":
    sys.exit(main())
