"""Data throughput: synthetic generator frames/s and loader snippets/s.

    PYTHONPATH=python .venv/bin/python benchmarks/bench_data.py [--frames 48] [--repeats 3] [--json out.json]

Generator: renders and writes ``--frames`` frames of one 640x192 sequence (PNG colour, depth and
mask, atomically) with 1 and with 2 worker processes; target >= 10 frames/s on 2 cores. The
2-worker run includes starting the processes, so the rate after the first chunk of frames
(steady state) is printed too, as are the CPU milliseconds per frame of the 1-worker run (the
machine may be shared).

Loader: ``KittiOdometryDataset`` over the generated sequence at 640x192, snippets/s for direct
decoding, for the resized-frame cache (warm), and through a ``DataLoader`` with 2 persistent
workers (after a first epoch that starts them).

Each number is the median of ``--repeats`` runs; ratios are against the 1-worker generator and
the direct-decoding loader of the same run.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from asanet._atomic import write_json_atomic  # standard library only: cheap for spawned workers

# torch and the datasets are imported inside the functions: the generator's worker processes are
# spawned and import this module again, which should stay cheap.


def median_time(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def read_all(dataset) -> None:
    for index in range(len(dataset)):
        dataset[index]


def read_epoch(loader) -> None:
    for _ in loader:
        pass


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=48, help="frames per generator run (default 48)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per measurement (median; default 3)")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args()
    import torch

    from asanet.data import KittiOdometryDataset
    from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset

    torch.set_num_threads(2)
    config = SyntheticConfig(sequences=1, frames=args.frames, width=640, height=192, seed=0)
    results: dict = {"frames": args.frames, "repeats": args.repeats, "size": [640, 192]}
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder) / "synthetic"
        cpu_start = time.process_time()
        for workers in (1, 2):
            steady = []

            def generate():
                marks = []
                write_synthetic_dataset(root, config, workers=workers,
                                        progress=lambda done, total: marks.append((time.perf_counter(), done)))
                (first_time, first_done), (last_time, last_done) = marks[0], marks[-1]
                steady.append((last_done - first_done) / max(last_time - first_time, 1e-9))

            seconds = median_time(generate, args.repeats)
            results[f"generator_frames_per_s_workers_{workers}"] = args.frames / seconds
            results[f"generator_steady_frames_per_s_workers_{workers}"] = statistics.median(steady)
            if workers == 1:  # CPU time of this process only: less sensitive to other load
                cpu = (time.process_time() - cpu_start) / args.repeats
                results["generator_cpu_ms_per_frame"] = 1e3 * cpu / args.frames
        results["generator_ratio_2_vs_1_workers"] = (
            results["generator_frames_per_s_workers_2"] / results["generator_frames_per_s_workers_1"]
        )

        direct = KittiOdometryDataset(root, size=(640, 192))
        snippets = len(direct)
        results["loader_snippets"] = snippets
        results["loader_snippets_per_s_direct"] = snippets / median_time(lambda: read_all(direct), args.repeats)
        cached = KittiOdometryDataset(root, size=(640, 192), cache_dir=Path(folder) / "cache")
        read_all(cached)  # warm the cache
        results["loader_snippets_per_s_cached"] = snippets / median_time(lambda: read_all(cached), args.repeats)
        loader = torch.utils.data.DataLoader(direct, batch_size=4, num_workers=2, persistent_workers=True)
        read_epoch(loader)  # start the workers
        results["loader_snippets_per_s_dataloader_2_workers"] = snippets / median_time(
            lambda loader=loader: read_epoch(loader), args.repeats)
        del loader
        results["loader_ratio_cached_vs_direct"] = (
            results["loader_snippets_per_s_cached"] / results["loader_snippets_per_s_direct"]
        )

    print(f"generator 640x192, {args.frames} frames, median of {args.repeats}:")
    for workers in (1, 2):
        print(f"  {workers} worker{'s' if workers > 1 else ' '}: "
              f"{results[f'generator_frames_per_s_workers_{workers}']:6.1f} frames/s overall, "
              f"{results[f'generator_steady_frames_per_s_workers_{workers}']:6.1f} after the first chunk")
    print(f"  2 vs 1 workers: x{results['generator_ratio_2_vs_1_workers']:.2f} overall (target >= 10 frames/s); "
          f"{results['generator_cpu_ms_per_frame']:.0f} ms CPU per frame with 1 worker")
    print(f"loader 640x192, {snippets} snippets with depth, mask and poses:")
    print(f"  direct decoding      : {results['loader_snippets_per_s_direct']:6.1f} snippets/s")
    print(f"  resized-frame cache  : {results['loader_snippets_per_s_cached']:6.1f} snippets/s "
          f"(x{results['loader_ratio_cached_vs_direct']:.2f})")
    print(f"  DataLoader, 2 workers: {results['loader_snippets_per_s_dataloader_2_workers']:6.1f} snippets/s")
    if args.json is not None:
        write_json_atomic(args.json, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
