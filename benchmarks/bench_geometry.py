"""Benchmark: full KITTI-00 odometry evaluation (4541 poses, 7-DoF), Eigen module vs numpy.

Times ``asanet.geometry.odometry_metrics(gt, est, align="7dof")`` (re-expression, Umeyama Sim(3),
KITTI segment errors over 100-800 m, ATE, RPE) against the vectorised float64 numpy version of
the same definitions that the tests compare against (asanet.geometry.reference), in the same run,
interleaved round by round so that both see the same machine load. Both start from poses in
memory (file reading is not timed). The results are checked to agree to 1e-9 before timing.

    PYTHONPATH=python .venv/bin/python benchmarks/bench_geometry.py [--trajectories DIR] [--json out.json]

It needs the real KITTI-00 trajectories beside the package: ``KITTI_00_gt.txt`` and
``KITTI_00_<estimate>.txt``, by default in ``../shared/data/trajectories`` beside the clone (where
CI keeps them, see its README), otherwise ``--trajectories DIR``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "2")  # the numpy side gets the same 2 threads

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from asanet import geometry  # noqa: E402
from asanet.geometry.reference import odometry_metrics as numpy_odometry_metrics  # noqa: E402
from measure import SOURCE_ROOT, machine_description, machine_line, write_json_atomically  # noqa: E402

#: Where CI keeps the real trajectories: ../shared/data/trajectories beside the clone.
TRAJECTORIES = SOURCE_ROOT.parent / "shared" / "data" / "trajectories"
TARGET_SPEEDUP = 20.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trajectories", type=Path, default=TRAJECTORIES,
                        help=f"folder with KITTI_00_gt.txt and KITTI_00_<estimate>.txt (default {TRAJECTORIES})")
    parser.add_argument("--estimate", default="ORB", help="KITTI_00_<estimate>.txt (default ORB)")
    parser.add_argument("--rounds", type=int, default=15, help="interleaved rounds (default 15)")
    parser.add_argument("--native-repeats", type=int, default=10, help="native calls per round (default 10)")
    parser.add_argument("--json", type=Path, help="also write the results to this JSON file")
    args = parser.parse_args()
    files = [args.trajectories / "KITTI_00_gt.txt", args.trajectories / f"KITTI_00_{args.estimate}.txt"]
    missing = [str(path) for path in files if not path.is_file()]
    if missing:
        parser.error(f"trajectory file(s) not found: {', '.join(missing)}; pass --trajectories DIR "
                     "(the real KITTI-00 trajectories, kept in ../shared/data/trajectories beside the clone in CI)")
    torch.set_num_threads(2)

    gt = geometry.read_trajectory(files[0], "kitti").poses
    est = geometry.read_trajectory(files[1], "kitti").poses

    native = geometry.odometry_metrics(gt, est, align="7dof")
    reference = numpy_odometry_metrics(gt, est, "7dof")
    for key in ("t_err", "r_err", "ate", "rpe_trans", "rpe_rot", "scale"):
        if not np.isclose(native[key], reference[key], rtol=1e-9, atol=0):
            raise SystemExit(f"native and numpy disagree on {key}: {native[key]!r} vs {reference[key]!r}")

    native_times, numpy_times = [], []
    for _ in range(args.rounds):
        for _ in range(args.native_repeats):
            start = time.perf_counter()
            geometry.odometry_metrics(gt, est, align="7dof")
            native_times.append(time.perf_counter() - start)
        start = time.perf_counter()
        numpy_odometry_metrics(gt, est, "7dof")
        numpy_times.append(time.perf_counter() - start)

    native_ms = 1e3 * statistics.median(native_times)
    numpy_ms = 1e3 * statistics.median(numpy_times)
    speedup = numpy_ms / native_ms
    results = {
        "benchmark": "kitti00_odometry_metrics_7dof",
        "poses": int(len(gt)),
        "segments": native["segments"],
        "estimate": args.estimate,
        "native_ms_median": native_ms,
        "numpy_ms_median": numpy_ms,
        "speedup": speedup,
        "target_speedup": TARGET_SPEEDUP,
        "native_samples": len(native_times),
        "numpy_samples": len(numpy_times),
        "t_err": native["t_err"],
        "r_err": native["r_err"],
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "machine": machine_description(),
    }
    print(f"KITTI-00 odometry evaluation, {len(gt)} poses, 7-DoF ({native['segments']} segments, "
          f"t_err {native['t_err']:.3f} %, r_err {native['r_err']:.3f} deg/100m)")
    print(f"  native (Eigen)  {native_ms:8.3f} ms  (median of {len(native_times)})")
    print(f"  numpy           {numpy_ms:8.3f} ms  (median of {len(numpy_times)})")
    print(f"  speedup         {speedup:8.1f}x  (target {TARGET_SPEEDUP:.0f}x; "
          f"load average {results['load_average_1min']:.2f})")
    print(f"  {machine_line(results['machine'])}")
    if args.json is not None:
        write_json_atomically(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
