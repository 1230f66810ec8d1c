"""Validation on held-out snippets: depth, ego-motion direction and moving-object masks.

Depth metrics (docs/evaluation.md) are computed on all pixels, on static pixels and on
moving-object pixels (where the data has ``dynamic_mask_gt``), median-scaled and unscaled. The
ego-motion is judged by the cosine between the estimated and true translation of each pair
(``prev`` and ``next``: a collapse onto one direction hides behind the minimum over sources, so
both are reported). ``M_dynamic`` of the phase-3 auto-selection at the finest scale is compared
with the true moving-object mask of the target (both sources pooled: each source's mask is one
prediction of the target's mask).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Optional, Sequence

import torch
from torch.utils.data import DataLoader, Subset

from ..eval import DepthMetricAccumulator, MaskMetricAccumulator, translation_direction_cosine
from ..losses import Objective, ObjectiveConfig
from ..networks.depth import disp_to_depth
from .system import DepthMotionSystem, evaluate_objective, run_networks


def _to(batch: dict, device: torch.device) -> dict:
    return {key: value.to(device) if isinstance(value, torch.Tensor) else value for key, value in batch.items()}


@torch.no_grad()
def validate(
    system: DepthMotionSystem,
    objective_config: ObjectiveConfig,
    dataset,
    indices: Sequence[int],
    device: torch.device,
    batch_size: int = 8,
) -> dict:
    """Metrics of the current networks on ``dataset[indices]`` (no augmentation).

    Returns:
        A flat dict: ``loss`` (phase-3 objective, or phase 1 for the baseline, at the finest scale
        and without the geometric term),
        ``abs_rel_all``/``_static``/``_moving`` (median-scaled AbsRel), ``depth`` (every
        :class:`~asanet.eval.DepthMetricAccumulator` result by region), ``cosine_prev``,
        ``cosine_next`` (mean translation cosine of each pair; NaN without true poses),
        ``dynamic_precision``/``_recall``/``_iou`` (NaN without masks or motion field), ``snippets``,
        ``depth_ground_truth``; without ground-truth depth the depth entries are left out
        (:func:`without_absent_depth`).
    """
    modes = {name: module.training for name, module in system.named_modules()}
    system.eval()
    try:
        return _validate(system, objective_config, dataset, indices, device, batch_size)
    finally:
        for name, module in system.named_modules():
            module.train(modes[name])


def _validate(system, objective_config, dataset, indices, device, batch_size) -> dict:
    phase = 3 if system.pose_network == "asanet" else 1
    # The validation loss leaves out the geometric term: it would need DepthNet on both sources.
    objective = Objective(replace(objective_config, num_scales=1, geometric_weight=0.0))
    regions = ("all", "static", "moving")
    depth_metrics = {region: DepthMetricAccumulator() for region in regions}
    masks = MaskMetricAccumulator()
    cosines: dict[str, list] = {"prev": [], "next": []}
    losses: list[float] = []
    loader = DataLoader(Subset(dataset, list(indices)), batch_size=batch_size, shuffle=False, num_workers=0)
    has_masks = has_poses = False
    for batch in loader:
        batch = _to(batch, device)
        target = batch["image"]
        outputs = run_networks(system, batch, phase, with_source_depth=False, augmented=False)
        result = evaluate_objective(objective, phase, batch, outputs)
        losses.append(float(result.loss) * target.shape[0])
        if "depth_gt" in batch:
            depth = disp_to_depth(outputs.target_disparities[0], objective_config.min_depth, objective_config.max_depth)
            gt = batch["depth_gt"]
            moving = batch.get("dynamic_mask_gt")
            depth_metrics["all"].add(depth, gt)
            if moving is not None:
                moving = moving > 0
                depth_metrics["static"].add(depth, gt, ~moving)
                depth_metrics["moving"].add(depth, gt, moving)
        if "prev_T_tgt" in batch:
            has_poses = True
            cosines["prev"].append(translation_direction_cosine(outputs.src_T_tgt[0], batch["prev_T_tgt"]))
            cosines["next"].append(translation_direction_cosine(outputs.src_T_tgt[1], batch["next_T_tgt"]))
        if "dynamic_mask_gt" in batch and phase == 3:
            has_masks = True
            true_mask = batch["dynamic_mask_gt"] > 0
            for source in range(result.dynamic_mask.shape[1]):
                masks.add(result.dynamic_mask[:, source : source + 1] > 0, true_mask)
    count = len(indices)
    summary: dict = {"snippets": count, "loss": sum(losses) / max(count, 1)}
    depth_results = {region: accumulator.result() for region, accumulator in depth_metrics.items()}
    summary["depth"] = depth_results
    for region in regions:
        summary[f"abs_rel_{region}"] = depth_results[region]["median_scaled"]["abs_rel"]
    for pair in ("prev", "next"):
        values = torch.cat(cosines[pair]) if has_poses else torch.empty(0)
        finite = values[torch.isfinite(values)]
        summary[f"cosine_{pair}"] = float(finite.mean()) if finite.numel() else math.nan
        summary[f"cosine_{pair}_min"] = float(finite.min()) if finite.numel() else math.nan
    mask_result = masks.result() if has_masks else {}
    for key in ("precision", "recall", "iou"):
        summary[f"dynamic_{key}"] = float(mask_result.get(key, math.nan))
    return without_absent_depth(summary)


#: What the logs and ``metrics.json`` say of held-out data without ground-truth depth.
NO_DEPTH_GROUND_TRUTH = "no ground-truth depth"


def without_absent_depth(summary: dict) -> dict:
    """Marks a summary whose snippets had no ``depth_gt`` (KITTI odometry, videos): its depth
    entries (``depth``, ``abs_rel_*``: undefined, NaN) are left out and ``depth_ground_truth``
    is False, with :data:`NO_DEPTH_GROUND_TRUTH` as ``note``; the pose and loss entries stay.
    With ground truth, ``depth_ground_truth`` is True and nothing else changes."""
    has_depth = summary["depth"]["all"]["images"] > 0
    summary["depth_ground_truth"] = has_depth
    if not has_depth:
        for key in ("depth", "abs_rel_all", "abs_rel_static", "abs_rel_moving"):
            summary.pop(key, None)
        summary["note"] = NO_DEPTH_GROUND_TRUTH
    return summary


__all__ = ["headline", "validate"]


def headline(summary: Optional[dict]) -> str:
    """One line of the metrics that matter most (for logs and the progress bar)."""
    if not summary:
        return ""
    parts = [NO_DEPTH_GROUND_TRUTH] if summary.get("depth_ground_truth") is False else []
    static = summary.get("abs_rel_static")
    # static pixels where the data has moving-object masks; all pixels where it has none (KITTI raw)
    depth_key = "abs_rel_static" if isinstance(static, float) and math.isfinite(static) else "abs_rel_all"
    for key, label in (
        (depth_key, "AbsRel"),
        ("cosine_prev", "cos-"),
        ("cosine_next", "cos+"),
        ("dynamic_iou", "IoU"),
    ):
        value = summary.get(key)
        if value is not None and isinstance(value, float) and math.isfinite(value):
            parts.append(f"{label} {value:.3f}")
    return ", ".join(parts)
