"""benchmarks/: bench_geometry.py says what it needs beside the package when that is missing, runs
with the package alone, and no benchmark imports the tests."""

import ast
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


def curved_trajectory(path: Path, poses: int, step: float, drift: float) -> None:
    """A KITTI file of ``poses`` camera-to-world poses along z, ``step`` metres apart, x drifting quadratically."""
    lines = [f"1 0 0 {drift * index * index:.6f} 0 1 0 0 0 0 1 {step * index:.6f}" for index in range(poses)]
    path.write_text("\n".join(lines) + "\n")


def test_the_benchmarks_folder_runs_beside_the_package_alone(tmp_path):
    """Copied away from the tests, the benchmark still runs: it imports the package and its own folder only."""
    shutil.copytree(ROOT / "benchmarks", tmp_path / "benchmarks", ignore=shutil.ignore_patterns("__pycache__"))
    trajectories = tmp_path / "trajectories"
    trajectories.mkdir()
    # Curved (not collinear: the 7-DoF alignment needs the rotation about the path determined).
    curved_trajectory(trajectories / "KITTI_00_gt.txt", 120, 2.0, drift=2e-3)
    curved_trajectory(trajectories / "KITTI_00_ORB.txt", 120, 2.1, drift=2.2e-3)
    result = run_benchmark(tmp_path / "benchmarks" / "bench_geometry.py", "--trajectories", str(trajectories),
                           "--rounds", "1", "--native-repeats", "1")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "KITTI-00 odometry evaluation, 120 poses" in result.stdout


def test_no_benchmark_imports_the_tests():
    """The dependency runs one way: tests may use the benchmarks, never the other way round."""
    offenders = []
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                names = [node.value] if "tests/" in node.value or node.value.startswith("tests.") else []
            offenders += [f"{path.name}: {name}" for name in names if name.split(".")[0] in ("tests", "conftest")
                          or name.startswith("tests/") or name.endswith("_testing")]
    assert offenders == []
