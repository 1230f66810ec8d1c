"""``asanet bench``: runs the benchmarks of a source checkout (``benchmarks/bench_*.py``).

Each benchmark measures the library against its reference in the same run and prints the ratio
(README, measuring). They live in the repository, not in the installed package: several import
the test suite's reference code. ``asanet bench`` finds them in the current folder or above it,
or beside the imported package (a source-tree or editable install), and runs each in its own
process with the Python and the ``asanet`` of this command.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path
from typing import Optional

from ._arguments import path_argument

#: Benchmark names and their scripts; ``all`` runs every one but ``learning`` (a 10-minute run).
BENCHMARKS = {
    "ops": "bench_ops.py",
    "geometry": "bench_geometry.py",
    "vo-latency": "bench_vo_latency.py",
    "train-step": "bench_train_step.py",
    "data": "bench_data.py",
    "learning": "bench_learning.py",
}
QUICK = ("ops", "geometry", "vo-latency", "train-step", "data")


def find_benchmarks(start: Optional[Path] = None) -> Path:
    """The ``benchmarks`` folder of the source checkout this runs in or from.

    Raises:
        FileNotFoundError: none found (an installed package without its repository).
    """
    import asanet

    candidates = []
    here = (start or Path.cwd()).resolve()
    candidates += [folder / "benchmarks" for folder in (here, *here.parents)]
    candidates.append(Path(asanet.__file__).resolve().parents[2] / "benchmarks")
    for folder in candidates:
        if (folder / BENCHMARKS["ops"]).is_file():
            return folder
    raise FileNotFoundError(
        "the benchmarks live in the asanet source repository (benchmarks/bench_*.py), and none was found here or "
        "above, nor beside the installed package: run `asanet bench` inside a checkout"
    )


def run_benchmark(folder: Path, name: str, arguments: list[str]) -> int:
    """Runs one benchmark in a child process (the same Python, this ``asanet`` first on the path)."""
    import asanet

    script = folder / BENCHMARKS[name]
    environment = dict(os.environ)
    package_root = str(Path(asanet.__file__).resolve().parents[1])
    environment["PYTHONPATH"] = os.pathsep.join(filter(None, [package_root, environment.get("PYTHONPATH")]))
    print(f"[bench] {name}: {script.name} {' '.join(arguments)}".rstrip(), file=sys.stderr, flush=True)
    return subprocess.run([sys.executable, str(script), *arguments], cwd=folder.parent, env=environment).returncode


def check_benchmarks(folder: Path) -> Path:
    """``folder`` if it holds the benchmark scripts; else FileNotFoundError naming it."""
    if not folder.is_dir():
        raise FileNotFoundError(f"--benchmarks: not a folder: {folder}")
    if not (folder / BENCHMARKS["ops"]).is_file():
        raise FileNotFoundError(f"--benchmarks: {folder} holds no {BENCHMARKS['ops']} (the repository's benchmarks/)")
    return folder


def run(args: argparse.Namespace) -> int:
    if args.name == "all" and args.arguments:
        raise ValueError("arguments after the name go to one benchmark; name it instead of 'all'")
    folder = check_benchmarks(args.benchmarks) if args.benchmarks is not None else find_benchmarks()
    names = list(QUICK) if args.name == "all" else [args.name]
    failed = [name for name in names if run_benchmark(folder, name, list(args.arguments)) != 0]
    if failed:
        raise ValueError(f"benchmark(s) failed: {', '.join(failed)} (their output is above)")
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "bench", help="run the benchmarks (each prints its ratio against the reference, measured in the same run)",
        description=(
            "Runs benchmarks/bench_NAME.py of the source checkout: ops (fused operators vs PyTorch), geometry "
            "(Eigen vs numpy), vo-latency (VO path vs a Monodepth2 PoseNet), train-step (a training step, native "
            "vs reference ops), data (loaders, generator), learning (a 10-minute training run's curve). 'all' runs "
            "all but learning. Arguments after NAME go to that benchmark (e.g. `asanet bench ops --repeats 3`)."
        ),
    )
    parser.add_argument("--benchmarks", type=path_argument, metavar="DIR",
                        help="the repository's benchmarks/ folder (default: found from here or the package)")
    parser.add_argument("name", nargs="?", default="all", choices=[*BENCHMARKS, "all"], help="which (default all)")
    parser.add_argument("arguments", nargs=argparse.REMAINDER, help="passed to the benchmark")
    parser.set_defaults(run=run)
