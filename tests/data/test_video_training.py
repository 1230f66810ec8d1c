"""``asanet train --data VIDEOS --fx --fy --cx --cy`` learns.

Three synthetic street sequences (the demo's size and generator) are written as MJPG videos; the
trainer holds the last one out for validation (no ground-truth depth: pose metrics only), decodes
each video once into its cache, and trains DepthNet and MotionNet's ego-motion (phase 1) for a
short run. The depth of the held-out sequence (the generator's true depth) then comes out closer to
the truth than the untrained networks' with the same initialisation.
"""

from __future__ import annotations

import json
from pathlib import Path

from asanet import cli
from asanet.data import KittiOdometryDataset
from asanet.data.images import read_image
from asanet.data.synthetic import SyntheticConfig, synthetic_intrinsics, write_synthetic_dataset
from asanet.demo.run import DEMO_SIZE
from asanet.eval.model import InferenceModel, load_model
from asanet.train.validation import validate
from kitti_layouts import write_video

#: Three sequences become videos: the trainer trains on two and validates on the third, whose true
#: depth then measures the trained networks.
SEQUENCES, FRAMES = 3, 80
HELD_OUT = f"{SEQUENCES - 1:02d}"
#: Phase 1 for one epoch of the two training videos' 156 snippets at batch 2: 78 steps, all at the
#: ``small`` configuration's learning rate (its drop for the last 3 epochs would cover the run).
#: Held-out AbsRel 0.536 -> 0.433 on an AVX2 Zen 2, against the bound of 0.9 times the untrained one.
EPOCHS, BATCH = 1, 2


def write_street_videos(synthetic: Path, folder: Path) -> list[Path]:
    """Every synthetic sequence as an MJPG ``.avi`` file in ``folder``."""
    folder.mkdir()
    videos = []
    for index in range(SEQUENCES):
        frames = sorted((synthetic / "sequences" / f"{index:02d}" / "image_2").glob("*.png"))
        videos.append(write_video(folder / f"street_{index:02d}.avi", [read_image(path) for path in frames]))
    return videos


def held_out_abs_rel(model: InferenceModel, synthetic: Path) -> float:
    """Median-scaled AbsRel of ``model`` over every snippet of the held-out sequence (what
    ``asanet eval-depth`` reports as ``all``)."""
    dataset = KittiOdometryDataset(synthetic, [HELD_OUT], size=model.size)
    summary = validate(model.system, model.config.objective, dataset, range(len(dataset)), model.device)
    return summary["depth"]["all"]["median_scaled"]["abs_rel"]


def test_training_on_videos_lowers_the_held_out_abs_rel(tmp_path, capsys):
    width, height = DEMO_SIZE
    synthetic = write_synthetic_dataset(tmp_path / "synthetic", SyntheticConfig(
        sequences=SEQUENCES, frames=FRAMES, width=width, height=height, seed=0))
    videos = write_street_videos(synthetic, tmp_path / "videos")
    K = synthetic_intrinsics(width, height)
    fx, fy, cx, cy = (str(float(value)) for value in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    run = tmp_path / "run"
    status = cli.main([
        "train", "--data", str(tmp_path / "videos"), "--config", "small", "--size", f"{width}x{height}",
        "--fx", fx, "--fy", fy, "--cx", cx, "--cy", cy, "--cache-dir", str(tmp_path / "cache"),
        "--out", str(run), "--quiet", "--phases", "1", "--epochs-per-phase", str(EPOCHS),
        "--batch-size", str(BATCH),
        "--set", "optim.lr_decay_epochs=0",
    ])
    assert status == 0
    printed = capsys.readouterr()
    assert "data: videos" in printed.out
    assert "training street_00.avi, street_01.avi; validation street_02.avi;" in printed.out
    assert "no ground-truth depth" in printed.out and "warning" not in printed.err
    assert len(list((tmp_path / "cache").glob("*/frames.json"))) == len(videos)  # each video decoded once

    report = tmp_path / "eval.json"
    status = cli.main(["eval-depth", "--checkpoint", str(run), "--data", str(synthetic), "--sequences", HELD_OUT,
                       "--json", str(report)])
    assert status == 0
    trained = json.loads(report.read_text())["all"]["median_scaled"]["abs_rel"]
    untrained = held_out_abs_rel(InferenceModel.untrained(load_model(run).config), synthetic)  # same seed
    assert trained < 0.9 * untrained, (untrained, trained)
