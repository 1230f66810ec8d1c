"""Learning benchmark: does training from scratch on a CPU lower the held-out depth error?

Writes ``asanet synth`` data (3 sequences of 200 frames at 160x64 unless told otherwise: 2 to
train on, the last held out) into a cache folder, trains the ``small`` configuration for a
wall-time budget on 2 threads, and prints the held-out curve against wall time: AbsRel
(median-scaled; static and moving-object pixels), the translation cosine of both pairs, the
``M_dynamic`` IoU and the validation loss, from the untrained networks (first row) to the end.

    PYTHONPATH=python .venv/bin/python benchmarks/bench_learning.py --minutes 10
    ... --data-seed 1            # data the defaults were not tuned on
    ... --set optim.learning_rate=1e-4 --set schedule.auto_mask_warmup_steps=0

The last line gives the AbsRel reduction against the untrained networks; ``--json PATH`` keeps
the whole result.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import torch

from asanet._atomic import write_json_atomic
from asanet.train.config import apply_overrides, config_from_dict, config_to_dict, load_config, parse_override
from asanet.train.trainer import train

COLUMNS = (
    ("elapsed_s", "min", lambda v: f"{v / 60:5.2f}"),
    ("phase", "ph", lambda v: f"{v:2d}"),
    ("epoch", "ep", lambda v: f"{v:2d}"),
    ("step", "step", lambda v: f"{v:5d}"),
    ("abs_rel_static", "AbsRel", lambda v: f"{v:6.3f}"),
    ("abs_rel_moving", "AbsRel mov", lambda v: f"{v:10.3f}"),
    ("cosine_prev", "cos prev", lambda v: f"{v:8.3f}"),
    ("cosine_next", "cos next", lambda v: f"{v:8.3f}"),
    ("dynamic_iou", "IoU dyn", lambda v: f"{v:7.3f}"),
    ("loss", "val loss", lambda v: f"{v:8.4f}"),
)


def ensure_data(folder: Path, sequences: int, frames: int, size: tuple[int, int], seed: int) -> Path:
    """Generates the synthetic sequences once (reused when the folder is complete)."""
    marker = folder / "sequences" / f"{sequences - 1:02d}" / "calib.txt"
    if marker.is_file():
        return folder
    from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset

    print(
        f"[bench] writing {sequences} synthetic sequences of {frames} frames ({size[0]}x{size[1]}) to {folder}",
        file=sys.stderr,
    )
    config = SyntheticConfig(sequences=sequences, frames=frames, width=size[0], height=size[1], seed=seed)
    write_synthetic_dataset(folder, config, workers=1)
    return folder


def format_table(validations: list[dict]) -> str:
    lines = ["  ".join(label for _, label, _ in COLUMNS)]
    for record in validations:
        cells = []
        for key, label, fmt in COLUMNS:
            value = record.get(key)
            ok = isinstance(value, (int, float)) and not (isinstance(value, float) and not math.isfinite(value))
            cells.append(fmt(value).rjust(len(label)) if ok else "-".rjust(len(label)))
        lines.append("  ".join(cells))
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="wall-time budget of the run (default 10)")
    parser.add_argument("--config", default="small", help="preset or configuration file (default small)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="configuration override")
    parser.add_argument("--data", default="benchmarks/results/synth-160x64", help="synthetic data cache folder")
    parser.add_argument("--data-seed", type=int, default=0, help="seed of the synthetic scenes (default 0)")
    parser.add_argument("--seed", type=int, default=0, help="initialisation and sampling seed (default 0)")
    parser.add_argument("--out", default="benchmarks/results/learning", help="run folder")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", help="write the result here")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    base = config_to_dict(load_config(args.config))
    size = tuple(base["data"]["size"])
    data = Path(f"{args.data}-seed{args.data_seed}")
    ensure_data(data, 3, 200, size, args.data_seed)
    values = apply_overrides(base, [parse_override(text) for text in args.set])
    values = apply_overrides(
        values,
        [
            {
                "data": {"root": str(data)},
                "seed": args.seed,
                "logging": {"out": args.out, "progress": False},
                "schedule": {"max_minutes": args.minutes},
            }
        ],
    )
    config = config_from_dict(values)
    started = time.perf_counter()
    train(config, overwrite=True)
    wall = time.perf_counter() - started
    validations = json.loads((Path(args.out) / "metrics.json").read_text())["validations"]
    print(format_table(validations))
    first, last = validations[0], validations[-1]
    reduction = 1.0 - last["abs_rel_static"] / first["abs_rel_static"]
    print(
        f"held-out AbsRel (median-scaled, static pixels) {first['abs_rel_static']:.3f} -> "
        f"{last['abs_rel_static']:.3f} ({100 * reduction:.0f} % lower) in {wall / 60:.1f} min; translation "
        f"cosine prev {last['cosine_prev']:.3f}, next {last['cosine_next']:.3f}"
    )
    if args.json:
        write_json_atomic(
            args.json,
            {
                "config": config_to_dict(config),
                "wall_s": wall,
                "validations": validations,
                "abs_rel_reduction": reduction,
            },
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
