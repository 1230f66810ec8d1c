"""benchmarks/bench_geometry.py says what it needs beside the package when that is missing."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import asanet

ROOT = Path(__file__).resolve().parents[2]
# The folder holding the asanet package under test (source tree or site-packages).
PACKAGE_PARENT = Path(asanet.__file__).resolve().parents[1]


def run_benchmark(script: Path, *arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(script), *arguments], capture_output=True, text=True, timeout=120,
        env={**os.environ, "PYTHONPATH": str(PACKAGE_PARENT)},
    )


def test_missing_trajectories_are_named_with_the_option_to_give_them(tmp_path):
    result = run_benchmark(ROOT / "benchmarks" / "bench_geometry.py", "--trajectories", str(tmp_path))
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    assert str(tmp_path / "KITTI_00_gt.txt") in result.stderr and "--trajectories" in result.stderr


def test_missing_source_checkout_is_explained(tmp_path):
    # The benchmarks folder alone, without the tests beside it (the trajectories are present).
    shutil.copytree(ROOT / "benchmarks", tmp_path / "benchmarks", ignore=shutil.ignore_patterns("__pycache__"))
    trajectories = tmp_path / "trajectories"
    trajectories.mkdir()
    for name in ("KITTI_00_gt.txt", "KITTI_00_ORB.txt"):
        (trajectories / name).write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 3)
    result = run_benchmark(tmp_path / "benchmarks" / "bench_geometry.py", "--trajectories", str(trajectories))
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    assert "tests/geometry/geometry_numpy_reference.py not found" in result.stderr
    assert "source checkout" in result.stderr
