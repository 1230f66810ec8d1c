"""The demo's pictures: per held-out snippet a grid of frames, depths, masks and photometric
errors (the paper's Fig. 4), and the aligned trajectories seen from above."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..eval.pictures import depth_picture, error_picture, grid, image_picture, mask_picture, write_picture
from .report import format_value

#: Snippets drawn, and how much each tile is enlarged.
PICTURED_SNIPPETS, TILE_SCALE = 3, 2


def pictured_indices(dataset, count: int = PICTURED_SNIPPETS, candidates: int = 24) -> list[int]:
    """``count`` held-out snippets with the most moving-object pixels among evenly spaced candidates."""
    from ..train.data import evenly_spaced

    scored = []
    for index in evenly_spaced(len(dataset), candidates):
        mask = dataset[index].get("dynamic_mask_gt")
        scored.append((float((mask > 0).float().mean()) if mask is not None else 0.0, index))
    chosen = sorted(index for _, index in sorted(scored, reverse=True)[:count])
    return chosen


@torch.no_grad()
def snippet_grid(models: dict, sample: dict) -> np.ndarray:
    """The grid of one snippet: frames; untrained, trained and true depth; ``M_auto``,
    ``M_dynamic`` and the true movers; the photometric error before and after auto-selecting."""
    from ..networks.depth import disp_to_depth
    from ..train.validation import moving_object_masks

    trained = models["asanet"]
    batch = {key: value[None] if isinstance(value, torch.Tensor) else value for key, value in sample.items()}
    # M_dynamic as the objective trains it; the auto-mask computed to show M_auto.
    found = moving_object_masks(trained.system, trained.config.objective, batch)
    outputs, result = found.outputs, found.result
    depth = disp_to_depth(outputs.target_disparities[0], trained.min_depth, trained.max_depth)[0, 0]
    untrained_depth = models["untrained"].depth(batch["image"])[0, 0]
    true_depth = batch["depth_gt"][0, 0] if "depth_gt" in batch else torch.zeros_like(depth)
    movers = batch["dynamic_mask_gt"][0, 0] if "dynamic_mask_gt" in batch else torch.zeros_like(depth)
    dynamic, attention = found.dynamic[0, 0].float(), found.attention_dynamic[0, 0]
    rigid, selected = result.pe_rigid[0, 0], result.pe_selected[0, 0]
    vmax = float(torch.quantile(rigid.flatten(), 0.98))
    rows = [
        [(image_picture(batch["image_prev"][0]), "I t-1"), (image_picture(batch["image"][0]), "I t"),
         (image_picture(batch["image_next"][0]), "I t+1")],
        [(depth_picture(untrained_depth), "depth, untrained"), (depth_picture(depth), "depth, trained"),
         (depth_picture(true_depth), "depth, true")],
        [(mask_picture(result.auto_mask[0, 0]), "M_auto"), (mask_picture(dynamic), "M_dynamic"),
         (error_picture(attention, 1.0), "ASA 1 - M_S"), (mask_picture(movers), "true movers")],
        [(error_picture(rigid, vmax), f"pe rigid {float(rigid.mean()):.3f}"),
         (error_picture(selected, vmax), f"pe auto-selected {float(selected.mean()):.3f}"),
         (error_picture((rigid - selected).clamp(min=0), vmax), "rigid - selected")],
    ]
    return grid(rows, scale=TILE_SCALE)


def trajectory_picture(path: Path, results: dict) -> None:
    """Ground truth and every model's trajectory after 7-DoF alignment, seen from above."""
    from ..geometry import align_trajectories
    from ..geometry.plot import draw_top_view

    gt = results["asanet"]["trajectory"]["gt"]
    curves, labels = [gt[:, :3, 3]], ["ground truth"]
    for name, label in (("asanet", "ASANet, trained"), ("baseline", "baseline, trained"), ("untrained", "untrained")):
        if name in results:
            aligned = align_trajectories(gt, results[name]["trajectory"]["est"], "7dof")
            curves.append(aligned.est[:, :3, 3])
            labels.append(f"{label} (t_err {format_value(results[name]['metrics']['t_err'], ' %', 1)})")
    draw_top_view(path, curves, labels=labels, title="held-out sequence, 7-DoF aligned")


def draw_pictures(folder: Path, models: dict, results: dict, data: Path, sequence: str) -> list[Path]:
    """Writes ``snippet_NNN.png`` for :func:`pictured_indices` and ``trajectory.png``; returns the paths."""
    from ..data import KittiOdometryDataset

    folder.mkdir(parents=True, exist_ok=True)
    dataset = KittiOdometryDataset(data, [sequence], size=models["asanet"].size)
    paths = []
    for index in pictured_indices(dataset):
        path = folder / f"snippet_{index:03d}.png"
        write_picture(path, snippet_grid(models, dataset[index]))
        paths.append(path)
    path = folder / "trajectory.png"
    trajectory_picture(path, results)
    return paths + [path]


__all__ = ["draw_pictures", "pictured_indices", "snippet_grid", "trajectory_picture"]
