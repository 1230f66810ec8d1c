"""Records the CPU kernels' outputs and gradients on a fixed set of inputs, or compares them with a
record, bit for bit: the check that a change to a kernel's code (a refactoring, a new register
path) leaves every result as it was, for the CPU capability it runs as.

    PYTHONPATH=python python scripts/kernel_outputs.py record FILE      (before the change)
    PYTHONPATH=python python scripts/kernel_outputs.py compare FILE     (after; exit status 1 on a difference)

Run each as every CPU capability the machine has (``ATEN_CPU_CAPABILITY=avx2`` or ``default``
for both commands, one FILE each): the builds round differently from each other, so a record
holds for the capability it was made with, which it stores and ``compare`` checks.

The cases: ``inverse_warp`` in float32 and float64, global and per-pixel poses, row widths with
and without a tail shorter than a vector, ``src`` as one tensor and as parts, both padding modes,
with gradients from ``warped``, ``coords`` and ``z``; ``photometric_error`` and ``ssim`` in both
dtypes on images whose rows are and are not a whole number of vectors.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import tempfile
from pathlib import Path

import torch

from asanet import ops
from asanet.geometry import so3_exp

DTYPES = (torch.float32, torch.float64)


def uniform(generator: torch.Generator, shape, dtype, low: float = 0.0, high: float = 1.0) -> torch.Tensor:
    return low + (high - low) * torch.rand(shape, generator=generator, dtype=dtype)


def warp_poses(generator: torch.Generator, kind: str, batch: int, height: int, width: int, dtype) -> torch.Tensor:
    """Small random rotations and translations: (B, 3, 4) global or (B, H, W, 3, 4) per pixel."""
    count = batch if kind == "global" else batch * height * width
    rotation = so3_exp(0.05 * torch.randn(count, 3, generator=generator, dtype=dtype))
    translation = 0.3 * torch.randn(count, 3, 1, generator=generator, dtype=dtype)
    pose = torch.cat([rotation, translation], 2)
    return pose if kind == "global" else pose.reshape(batch, height, width, 3, 4)


def warp_results(generator: torch.Generator, dtype, kind: str, width: int, parts: bool, padding: str) -> list:
    """inverse_warp's outputs and the gradients of a random weighting of warped, coords and z."""
    batch, height = 3, 11
    K = torch.tensor([[0.58 * width, 0, 0.5 * width - 0.5], [0, 1.92 * height, 0.5 * height - 0.5], [0, 0, 1]],
                     dtype=dtype)
    image = uniform(generator, (batch, 3, height, width), dtype)
    source_depth = uniform(generator, (batch, 1, height, width), dtype, 1, 31)
    depth = uniform(generator, (batch, 1, height, width), dtype, 0.5, 30.5).requires_grad_()
    pose = warp_poses(generator, kind, batch, height, width, dtype).requires_grad_()
    if parts:
        leaves = [source_depth.requires_grad_()]
        result = ops.inverse_warp((image, source_depth), depth, K, pose, padding)
        warped = list(result.warped)
    else:
        leaves = [torch.cat([image, source_depth], 1).requires_grad_()]
        result = ops.inverse_warp(leaves[0], depth, K, pose, padding)
        warped = [result.warped]
    outputs = warped + [result.coords, result.z]
    loss = sum((output * uniform(generator, output.shape, dtype)).sum() for output in outputs)
    gradients = torch.autograd.grad(loss, leaves + [depth, pose])
    return [output.detach() for output in outputs] + [result.valid, *gradients]


def image_results(generator: torch.Generator, dtype, op, width: int) -> list:
    """An image op's output and the gradients of a random weighting of it to both inputs."""
    pred = uniform(generator, (2, 3, 9, width), dtype).requires_grad_()
    target = uniform(generator, (2, 3, 9, width), dtype).requires_grad_()
    output = op(pred, target)
    gradients = torch.autograd.grad((output * uniform(generator, output.shape, dtype)).sum(), [pred, target])
    return [output.detach(), *gradients]


def all_results() -> dict:
    """Every case's tensors, by the case's name, from one seeded generator."""
    generator = torch.Generator().manual_seed(1)
    results = {}
    for dtype, kind, width, parts, padding in itertools.product(DTYPES, ("global", "per-pixel"), (37, 64, 200),
                                                               (False, True), ("border", "zeros")):
        name = f"inverse_warp {dtype} {kind} W={width} {'parts' if parts else 'one tensor'} {padding}"
        results[name] = warp_results(generator, dtype, kind, width, parts, padding)
    for (op_name, op), dtype, width in itertools.product(
            (("photometric_error", ops.photometric_error), ("ssim", ops.ssim)), DTYPES, (21, 64, 333)):
        results[f"{op_name} {dtype} W={width}"] = image_results(generator, dtype, op, width)
    return results


def bitwise_equal(first: torch.Tensor, second: torch.Tensor) -> bool:
    """Same dtype, shape and bits (NaN where the other has NaN)."""
    if first.dtype != second.dtype or first.shape != second.shape:
        return False
    integer = {torch.float32: torch.int32, torch.float64: torch.int64}.get(first.dtype)
    if integer is None:
        return torch.equal(first, second)
    return torch.equal(first.contiguous().view(integer), second.contiguous().view(integer))


def capability() -> str:
    return torch.backends.cpu.get_cpu_capability()


def record(path: Path) -> int:
    """Writes the record atomically (a temporary file in the same folder, renamed over ``path``)."""
    payload = {"capability": capability(), "results": all_results()}
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    os.close(handle)
    torch.save(payload, temporary)
    os.replace(temporary, path)
    print(f"recorded {len(payload['results'])} cases as CPU capability {payload['capability']} in {path}")
    return 0


def compare(path: Path) -> int:
    before = torch.load(path)
    if before["capability"] != capability():
        print(f"{path} was recorded as CPU capability {before['capability']}, this run is {capability()}: "
              f"set ATEN_CPU_CAPABILITY to compare like with like", file=sys.stderr)
        return 2
    now = all_results()
    differing = [(name, index) for name, tensors in now.items()
                 for index, (tensor, recorded) in enumerate(zip(tensors, before["results"][name]))
                 if not bitwise_equal(tensor, recorded)]
    for name, index in differing:
        print(f"differs: {name}, tensor {index}")
    print(f"{len(now)} cases as CPU capability {capability()}: "
          f"{'all bitwise as recorded' if not differing else f'{len(differing)} tensors differ'}")
    return 1 if differing else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("action", choices=("record", "compare"))
    parser.add_argument("file", type=Path, help="the record to write or to compare with")
    args = parser.parse_args(argv)
    if args.action == "record":
        return record(args.file)
    if not args.file.is_file():
        parser.error(f"file: no record at {args.file} (make one with `record` first)")
    return compare(args.file)


if __name__ == "__main__":
    torch.set_num_threads(2)  # as the benchmarks run; the kernels' results do not depend on it
    sys.exit(main())
