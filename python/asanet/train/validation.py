"""Validation on held-out snippets: depth, ego-motion direction and moving-object masks.

Depth metrics (docs/evaluation.md) are computed on all pixels, on static pixels and on
moving-object pixels (where the data has ``dynamic_mask_gt``), median-scaled and unscaled. The
ego-motion is judged by the cosine between the estimated and true translation of each pair
(``prev`` and ``next``: a collapse onto one direction hides behind the minimum over sources, so
both are reported).

Moving objects (docs/evaluation.md, moving-object masks) are judged as the objective trains them
(:func:`moving_object_masks`): ``M_dynamic`` is the phase-3 auto-selection of the training
configuration (both tests of eq. 10, its ``η`` and ``λ_G``) at the finest scale, taken at the
source the per-pixel minimum chose (1 where the target pixel's loss came from the motion-field
warp); the ASA attention predicts "moving" where the finest ASA block's static attention is
below 1/2 (``1 - M_S > 1/2``, the dynamic share). Both are compared with the target's true
moving-object mask, and reported with the share of pixels they select beside the movers' share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Optional, Sequence

import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, Subset

from ..losses import Objective, ObjectiveConfig, ObjectiveResult, selected_dynamic_mask
from ..metrics import DepthMetricAccumulator, MaskMetricAccumulator, translation_direction_cosine
from ..networks.depth import disp_to_depth
from ..networks.system import DepthMotionSystem, NetworkOutputs, run_networks

#: The ASA block whose attention is compared with the true movers: the last of ``layer1``
#: (stride 4, the finest attention with two distinct paths).
FINEST_ATTENTION_BLOCK = 1


@dataclass
class MovingObjectMasks:
    """What the networks find moving in a batch of targets (:func:`moving_object_masks`).

    Attributes:
        outputs: the networks' outputs (phase 3, source depths as the objective needs them, the
            attention maps).
        result: the phase-3 objective of the training configuration at the finest scale.
        dynamic: ``(B, 1, H, W)`` bool, ``M_dynamic`` as trained: the pixel's loss came from the
            motion-field warp (:func:`asanet.losses.selected_dynamic_mask`).
        attention_dynamic: ``(B, 1, H, W)`` float in ``(0, 1)``, ``1 - M_S`` of the finest ASA
            block, bilinearly upsampled to the input and averaged over the two pairs.
    """

    outputs: NetworkOutputs
    result: ObjectiveResult
    dynamic: torch.Tensor
    attention_dynamic: torch.Tensor


@torch.no_grad()
def moving_object_masks(system: DepthMotionSystem, objective_config: ObjectiveConfig, batch: dict) -> MovingObjectMasks:
    """``M_dynamic`` exactly as the objective trains it, and the ASA attention, on a batch.

    The objective is the training one (``objective_config``: its ``η``, ``λ_G``, padding) at the
    finest scale only: scale 0's selection does not depend on the other scales. The auto-mask is
    computed (for the pictures) but does not change ``M_dynamic``.

    Args:
        system: an ASANet :class:`DepthMotionSystem` (``pose_network="asanet"``).
        objective_config: the configuration the networks were trained with.
        batch: snippets with ``image``, ``image_prev``, ``image_next`` ``(B, 3, H, W)`` and ``K``.
    """
    if system.pose_network != "asanet":
        raise ValueError(f"moving-object masks need MotionNet (pose_network 'asanet'), got {system.pose_network!r}")
    objective = Objective(replace(objective_config, num_scales=1, auto_mask=True))
    outputs = run_networks(system, batch, 3, with_source_depth=objective.uses_geometric, augmented=False,
                           with_attention=True)
    result = objective.of_batch(3, batch, outputs)
    dynamic = selected_dynamic_mask(result.dynamic_mask, result.source_index) > 0
    size = tuple(batch["image"].shape[-2:])
    static_attention = torch.stack([F.interpolate(per_pair[FINEST_ATTENTION_BLOCK][:, :1], size=size, mode="bilinear",
                                                  align_corners=False) for per_pair in outputs.attention_maps]).mean(0)
    return MovingObjectMasks(outputs, result, dynamic, 1.0 - static_attention)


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
        A flat dict: ``loss`` (phase-3 objective of the training configuration, or phase 1 for the
        baseline, at the finest scale),
        ``abs_rel_all``/``_static``/``_moving`` (median-scaled AbsRel), ``depth`` (every
        :class:`~asanet.metrics.DepthMetricAccumulator` result by region), ``cosine_prev``,
        ``cosine_next`` (mean translation cosine of each pair; NaN without true poses),
        ``dynamic_precision``/``_recall``/``_iou``/``_share`` (``M_dynamic`` as trained, and the
        share of pixels it selects), ``attention_precision``/``_recall``/``_iou``/``_share`` (the
        ASA attention), ``movers_share`` (the true movers' share of the pixels; all NaN without
        masks or motion field), ``snippets``,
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


class _ValidationTotals:
    """What :func:`validate` accumulates over the held-out batches."""

    REGIONS = ("all", "static", "moving")
    MASKS = ("dynamic", "attention")

    def __init__(self) -> None:
        self.depth = {region: DepthMetricAccumulator() for region in self.REGIONS}
        self.masks = {name: MaskMetricAccumulator() for name in self.MASKS}
        self.selected = {name: 0 for name in self.MASKS}
        self.pixels = self.moving_pixels = 0
        self.cosines: dict[str, list] = {"prev": [], "next": []}
        self.losses: list[float] = []
        self.has_masks = self.has_poses = False

    def add_depth(self, depth: torch.Tensor, batch: dict) -> None:
        gt, moving = batch["depth_gt"], batch.get("dynamic_mask_gt")
        self.depth["all"].add(depth, gt)
        if moving is not None:
            moving = moving > 0
            self.depth["static"].add(depth, gt, ~moving)
            self.depth["moving"].add(depth, gt, moving)

    def add_masks(self, found: MovingObjectMasks, true_mask: torch.Tensor) -> None:
        self.has_masks = True
        predictions = {"dynamic": found.dynamic, "attention": found.attention_dynamic > 0.5}
        for name, predicted in predictions.items():
            self.masks[name].add(predicted, true_mask)
            self.selected[name] += int(predicted.sum())
        self.pixels += true_mask.numel()
        self.moving_pixels += int(true_mask.sum())

    def add_cosines(self, src_T_tgt, batch: dict) -> None:
        self.has_poses = True
        self.cosines["prev"].append(translation_direction_cosine(src_T_tgt[0], batch["prev_T_tgt"]))
        self.cosines["next"].append(translation_direction_cosine(src_T_tgt[1], batch["next_T_tgt"]))


def _validate(system, objective_config, dataset, indices, device, batch_size) -> dict:
    asanet = system.pose_network == "asanet"
    totals = _ValidationTotals()
    baseline_objective = Objective(replace(objective_config, num_scales=1))
    loader = DataLoader(Subset(dataset, list(indices)), batch_size=batch_size, shuffle=False, num_workers=0)
    for batch in loader:
        batch = _to(batch, device)
        if asanet:  # the phase-3 objective, as trained, and what it finds moving
            found = moving_object_masks(system, objective_config, batch)
            outputs, result = found.outputs, found.result
            if "dynamic_mask_gt" in batch:
                totals.add_masks(found, batch["dynamic_mask_gt"] > 0)
        else:  # the baseline: phase 1
            outputs = run_networks(system, batch, 1, with_source_depth=baseline_objective.uses_geometric,
                                   augmented=False)
            result = baseline_objective.of_batch(1, batch, outputs)
        totals.losses.append(float(result.loss) * batch["image"].shape[0])
        if "depth_gt" in batch:
            depth = disp_to_depth(outputs.target_disparities[0], objective_config.min_depth, objective_config.max_depth)
            totals.add_depth(depth, batch)
        if "prev_T_tgt" in batch:
            totals.add_cosines(outputs.src_T_tgt, batch)
    return _summary(totals, len(indices))


def _summary(totals: _ValidationTotals, count: int) -> dict:
    """The flat dict :func:`validate` returns."""
    summary: dict = {"snippets": count, "loss": sum(totals.losses) / max(count, 1)}
    depth_results = {region: accumulator.result() for region, accumulator in totals.depth.items()}
    summary["depth"] = depth_results
    for region in totals.REGIONS:
        summary[f"abs_rel_{region}"] = depth_results[region]["median_scaled"]["abs_rel"]
    for pair in ("prev", "next"):
        values = torch.cat(totals.cosines[pair]) if totals.has_poses else torch.empty(0)
        finite = values[torch.isfinite(values)]
        summary[f"cosine_{pair}"] = float(finite.mean()) if finite.numel() else math.nan
        summary[f"cosine_{pair}_min"] = float(finite.min()) if finite.numel() else math.nan
    for name in totals.MASKS:
        mask_result = totals.masks[name].result() if totals.has_masks else {}
        for key in ("precision", "recall", "iou"):
            summary[f"{name}_{key}"] = float(mask_result.get(key, math.nan))
        summary[f"{name}_share"] = totals.selected[name] / totals.pixels if totals.has_masks else math.nan
    summary["movers_share"] = totals.moving_pixels / totals.pixels if totals.has_masks else math.nan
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


__all__ = ["MovingObjectMasks", "moving_object_masks", "validate", "validation_headline"]


def validation_headline(summary: Optional[dict]) -> str:
    """One line of a :func:`validate` summary's metrics that matter most (for the trainer's log lines)."""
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
        ("dynamic_share", "share"),
        ("attention_iou", "ASA IoU"),
    ):
        value = summary.get(key)
        if value is not None and isinstance(value, float) and math.isfinite(value):
            parts.append(f"{label} {value:.3f}")
    return ", ".join(parts)
