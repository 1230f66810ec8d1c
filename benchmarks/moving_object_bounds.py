"""What ``M_dynamic`` (paper eq. 10) could find with a perfect or a best-fit motion field.

For a training checkpoint and the ``asanet synth`` data it was trained on, on the held-out
sequence, with the checkpoint's depth and ego-motion as they are:

1. **The true correspondence.** Every target pixel that sees a moving car is warped to where the
   generator's car and camera motion put it in each source
   (:meth:`asanet.data.synthetic.SyntheticSequence.mover_correspondence`). The share of those
   pixels whose rigid-warp photometric error (minimum over the sources) exceeds ``η`` times the
   true one's is the recall a perfect motion field could give the photometric test of eq. 10
   (also with the floor ``ε_p`` of ``objective.auto_select_pe_floor``).
2. **Fitted fields.** No network: a free residual translation per pixel (or on a grid 1/8 of the
   image, upsampled bilinearly) is fit on each held-out batch by Adam on the phase-2 objective of
   the checkpoint's configuration, everywhere or on the true movers only; then ``M_dynamic`` is
   the phase-3 rule on it, scored against the true movers. This is what the best decoder could
   reach with the same photometric gradients. "photometric test" variants drop the geometric term
   (``λ_G = 0``: its test in eq. 10 and its loss); "coarse to fine" ones fit on blurred images
   first (:data:`COARSE_TO_FINE_SIGMAS`). Each is also scored with a stricter rule: ``M_dynamic``
   only where the field moves the pixel more than ``--moved-pixels`` from the rigid warp.
3. **How far the field must move the movers**: the distance in pixels between the true
   correspondence and the rigid warp's, with the generator's depth and ego-motion and with the
   checkpoint's. A warp's error has a gradient over about a pixel (bilinear sampling), so a field
   that starts at zero can follow only a correspondence that near.

    PYTHONPATH=python .venv/bin/python benchmarks/moving_object_bounds.py --checkpoint RUN --data D --seed 7

``--seed`` (and ``--movers``) must be those ``asanet synth`` wrote ``D`` with: the sequence is
rendered again and checked against the stored depth. ``--json PATH`` keeps the result.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, Subset

from asanet import ops
from asanet._atomic import write_json_atomic
from asanet.data import KittiOdometryDataset
from asanet.data.images import read_image
from asanet.data.synthetic import SyntheticConfig, SyntheticSequence
from asanet.eval.model import load_model
from asanet.losses import Objective, ObjectiveInputs, selected_dynamic_mask
from asanet.metrics import MaskMetricAccumulator
from asanet.networks.depth import disp_to_depth
from asanet.networks.system import run_networks
from asanet.train.data import evenly_spaced


@dataclass(frozen=True)
class Variant:
    """One fitted-field bound: the field's resolution (``grid``: 1 per pixel, 8 on a grid 1/8 of
    the image), where it may be non-zero, whether eq. 10 keeps its geometric test, whether the
    sparsity and group smoothness of Li et al. (2020) weigh on it, and whether it is fit coarse to
    fine (:data:`COARSE_TO_FINE_SIGMAS`)."""

    name: str
    grid: int
    only_movers: bool
    geometric: bool
    regularised: bool = False
    coarse_to_fine: bool = False


VARIANTS = (
    Variant("per pixel, movers only, both tests", 1, True, True),
    Variant("1/8 grid, movers only, both tests", 8, True, True),
    Variant("per pixel, movers only, photometric test", 1, True, False),
    Variant("1/8 grid, movers only, photometric test", 8, True, False),
    Variant("per pixel, everywhere, both tests", 1, False, True),
    Variant("1/8 grid, everywhere, both tests", 8, False, True),
    Variant("1/8 grid, everywhere, photometric test", 8, False, False),
    Variant("1/8 grid, everywhere, photometric test, sparse + group-smooth", 8, False, False, regularised=True),
    Variant("1/8 grid, movers only, both tests, coarse to fine", 8, True, True, coarse_to_fine=True),
    Variant("1/8 grid, movers only, photometric test, coarse to fine", 8, True, False, coarse_to_fine=True),
    Variant("1/8 grid, everywhere, both tests, coarse to fine", 8, False, True, coarse_to_fine=True),
    Variant("1/8 grid, everywhere, photometric test, coarse to fine", 8, False, False, coarse_to_fine=True),
)

#: Gaussian blurs (standard deviation, pixels) of the images in the stages of a coarse-to-fine fit,
#: an equal share of the steps each: a blurred image's error has a gradient that reaches about
#: as far as its blur, so the fit can follow a correspondence several pixels away.
COARSE_TO_FINE_SIGMAS = (4.0, 2.0, 1.0, 0.0)


def gaussian_blur(images: torch.Tensor, sigma: float) -> torch.Tensor:
    """``(B, C, H, W)`` images blurred by a separable Gaussian of ``sigma`` pixels (reflected edges)."""
    if sigma == 0:
        return images
    radius = int(3 * sigma)
    taps = torch.exp(-0.5 * (torch.arange(-radius, radius + 1, dtype=images.dtype) / sigma) ** 2)
    taps = (taps / taps.sum()).repeat(images.shape[1], 1, 1, 1)
    padded = F.pad(images, (radius, radius, 0, 0), mode="reflect")
    rows = F.conv2d(padded, taps, groups=images.shape[1])
    padded = F.pad(rows, (0, 0, radius, radius), mode="reflect")
    return F.conv2d(padded, taps.transpose(2, 3), groups=images.shape[1])


def held_out_sequence(data: Path, sequence: str, seed: int, movers: int) -> SyntheticSequence:
    """The generator's sequence behind ``data/sequences/<sequence>``, checked against its depth."""
    images = sorted((data / "sequences" / sequence / "image_2").glob("*.png"))
    if not images:
        raise SystemExit(f"--data {data}: no sequences/{sequence}/image_2/*.png (not `asanet synth` output?)")
    height, width = read_image(images[0]).shape[:2]
    count = len(list((data / "sequences").iterdir()))
    config = SyntheticConfig(sequences=count, frames=len(images), width=width, height=height, movers=movers, seed=seed)
    generated = SyntheticSequence(config, int(sequence))
    stored = KittiOdometryDataset(data, [sequence], size=None)[0]["depth_gt"][0].numpy()
    depth = generated.render(1).depth
    if not np.allclose(np.where(depth < 255.0, depth, 0.0), stored, atol=0.01):
        raise SystemExit(f"--data {data} was not written by `asanet synth --seed {seed} --movers {movers}`")
    return generated


def true_coordinates(generated: SyntheticSequence, target: int) -> list[torch.Tensor]:
    """Per source (previous, next), the ``(H, W, 2)`` true pixel ``(u, v)`` of every mover pixel (NaN elsewhere)."""
    return [torch.from_numpy(generated.mover_correspondence(target, source)).float()
            for source in (target - 1, target + 1)]


def true_correspondence_error(batch: dict, generated: SyntheticSequence, target: int, ssim_weight: float,
                              rigid_coords: list) -> torch.Tensor:
    """``(H, W)`` photometric error of the true correspondence (minimum over both sources; inf off the movers).

    Off the movers each source is sampled where the rigid warp puts the pixel (``rigid_coords``,
    per source ``(1, 2, H, W)``), as a perfect motion field would leave it: the SSIM window of a
    mover pixel beside the background then sees the background where it belongs.
    """
    errors = []
    for coords, rigid, key in zip(true_coordinates(generated, target), rigid_coords, ("image_prev", "image_next")):
        height, width = coords.shape[:2]
        coords, on_mover = coords.to(batch[key].dtype), torch.isfinite(coords).all(-1)
        coords = torch.where(on_mover[..., None], coords, rigid[0].permute(1, 2, 0).to(coords.dtype))
        grid = torch.stack([2 * coords[..., 0] / (width - 1) - 1, 2 * coords[..., 1] / (height - 1) - 1], -1)
        warped = F.grid_sample(batch[key], grid[None], align_corners=True, padding_mode="border")
        error = ops.photometric_error(warped, batch["image"], ssim_weight)[0, 0]
        errors.append(torch.where(on_mover, error, torch.full_like(error, float("inf"))))
    return torch.stack(errors).amin(0)


def warp_coordinates(image: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, poses) -> list:
    """Per pose (global or per pixel), the ``(B, 2, H, W)`` pixel where its warp puts each target pixel."""
    return [ops.inverse_warp(image, depth, K, pose).coords for pose in poses]


def finest_depth(disparities, config) -> torch.Tensor:
    """The ``(B, 1, H, W)`` depth of DepthNet's finest disparity, as the objective converts it."""
    return disp_to_depth(disparities[0], config.min_depth, config.max_depth)


def rigid_coordinates(batch: dict, outputs, config) -> list:
    """Per source, the ``(1, 2, H, W)`` pixel where the checkpoint's rigid warp puts each target pixel."""
    depth = finest_depth(outputs.target_disparities, config)
    return warp_coordinates(batch["image"], depth, batch["K"], outputs.src_T_tgt)


@torch.no_grad()
def true_correspondence_bound(model, dataset, generated, indices, eta: float, pe_floor: float) -> dict:
    """Share of mover pixels where the rigid warp's error exceeds ``η`` times the true correspondence's."""
    objective = Objective(replace(model.config.objective, num_scales=1))
    rigid_errors, true_errors = [], []
    for index in indices:
        sample = dataset[index]
        batch = {key: value[None] if isinstance(value, torch.Tensor) else value for key, value in sample.items()}
        movers = batch["dynamic_mask_gt"][0, 0] > 0
        if not movers.any():
            continue
        outputs = run_networks(model.system, batch, 1, with_source_depth=objective.uses_geometric, augmented=False)
        rigid = objective.of_batch(1, batch, outputs).pe_rigid[0, 0]
        target = int(dataset.records[index].frames[1].stem)
        true = true_correspondence_error(batch, generated, target, objective.config.ssim_weight,
                                         rigid_coordinates(batch, outputs, objective.config))
        seen = movers & torch.isfinite(true)
        rigid_errors.append(rigid[seen])
        true_errors.append(true[seen])
    rigid, true = torch.cat(rigid_errors), torch.cat(true_errors)
    return {"mover_pixels": int(rigid.numel()), "rigid_median": float(rigid.median()),
            "true_median": float(true.median()), "recall": float((rigid > eta * true).float().mean()),
            "recall_with_floor": float((rigid + pe_floor > eta * (true + pe_floor)).float().mean())}


@torch.no_grad()
def residual_displacement(model, dataset, generated, indices) -> dict:
    """Pixels between the true correspondence of the movers and the rigid warp's: the flow the
    motion field has to add, with the generator's depth and ego-motion and with the checkpoint's.

    Bilinear sampling gives a warp's photometric error a gradient from the four pixels around
    the sampled point only, so a field that starts at zero sees a mover's correspondence only
    where it is within about a pixel of the rigid warp's.
    """
    config, found = model.config.objective, {"generator": [], "checkpoint": []}
    for index in indices:
        batch = {key: value[None] if isinstance(value, torch.Tensor) else value
                 for key, value in dataset[index].items()}
        outputs = run_networks(model.system, batch, 1, with_source_depth=False, augmented=False)
        true_depth = batch["depth_gt"]
        true_depth = torch.where(true_depth > 0, true_depth, torch.full_like(true_depth, 1e3))  # the sky far away
        rigid = {"generator": warp_coordinates(batch["image"], true_depth, batch["K"],
                                               [batch["prev_T_tgt"], batch["next_T_tgt"]]),
                 "checkpoint": rigid_coordinates(batch, outputs, config)}
        target = int(dataset.records[index].frames[1].stem)
        for source, true in enumerate(true_coordinates(generated, target)):
            seen = torch.isfinite(true).all(-1) & (batch["dynamic_mask_gt"][0, 0] > 0)
            for name in found:
                found[name].append((true - rigid[name][source][0].permute(1, 2, 0))[seen].norm(dim=-1))
    result = {}
    for name, distances in found.items():
        distance = torch.cat(distances)
        result[name] = {"median_px": float(distance.median()), "within_1px": float((distance <= 1).float().mean()),
                        "beyond_2px": float((distance > 2).float().mean()),
                        "p90_px": float(distance.quantile(0.9))}
    return result


def fit_field(objective: Objective, inputs: ObjectiveInputs, movers: torch.Tensor, variant: Variant,
              steps: int, lr: float) -> list:
    """Per source, the residual ``(B, 6, H, W)`` (translation only) fit by Adam on the phase-2 objective."""
    batch, _, height, width = inputs.target.shape
    grid = variant.grid
    free = [torch.zeros(batch, 3, height // grid, width // grid, requires_grad=True) for _ in inputs.sources]
    where = movers.to(inputs.target.dtype) if variant.only_movers else 1.0

    def residuals():
        full = [F.interpolate(f, size=(height, width), mode="bilinear", align_corners=False) if grid > 1 else f
                for f in free]
        return [[torch.cat([torch.zeros_like(t), t * where], 1)] for t in full]

    optimiser = torch.optim.Adam(free, lr=lr)
    sigmas = COARSE_TO_FINE_SIGMAS if variant.coarse_to_fine else (0.0,)
    for stage, sigma in enumerate(sigmas):
        seen = replace(inputs, target=gaussian_blur(inputs.target, sigma),
                       sources=[gaussian_blur(source, sigma) for source in inputs.sources])
        for _ in range(steps * (stage + 1) // len(sigmas) - steps * stage // len(sigmas)):
            loss = objective.compute(2, replace(seen, motion_residuals=residuals())).loss
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    with torch.no_grad():
        return residuals()


@torch.no_grad()
def field_moves(inputs: ObjectiveInputs, residuals: list, config, pixels: float) -> torch.Tensor:
    """``(B, S, H, W)`` whether each source's field warp puts a pixel more than ``pixels`` away
    from where the rigid warp puts it (the target's depth of the finest scale)."""
    depth = finest_depth(inputs.target_disparities, config)
    rigid = warp_coordinates(inputs.target, depth, inputs.K, inputs.src_T_tgt)
    field = warp_coordinates(inputs.target, depth, inputs.K, [ops.motion_field_pose(residual[0], pose)
                                                              for residual, pose in zip(residuals, inputs.src_T_tgt)])
    return torch.stack([(f - r).norm(dim=1) > pixels for f, r in zip(field, rigid)], 1)


def fitted_field_bound(model, dataset, indices, variant, args) -> dict:
    """``M_dynamic`` of the phase-3 rule on fields fit per batch, against the true movers."""
    config = replace(model.config.objective, num_scales=1, auto_mask=True, auto_select_pe_floor=args.pe_floor,
                     auto_select_ge_floor=args.ge_floor)
    if not variant.geometric:
        config = replace(config, geometric_weight=0.0)
    if variant.regularised:
        config = replace(config, motion_sparsity_weight=args.sparsity, motion_group_smoothness_weight=args.group)
    objective, pixels = Objective(config), 0
    found, selected = {"rule": MaskMetricAccumulator(), "moved": MaskMetricAccumulator()}, {"rule": 0, "moved": 0}
    for batch in DataLoader(Subset(dataset, list(indices)), batch_size=8):
        with torch.no_grad():
            outputs = run_networks(model.system, batch, 3, with_source_depth=objective.uses_geometric, augmented=False)
        inputs, movers = ObjectiveInputs.of_batch(batch, outputs), batch["dynamic_mask_gt"] > 0
        residuals = fit_field(objective, inputs, movers, variant, args.steps, args.lr)
        with torch.no_grad():
            result = objective.compute(3, replace(inputs, motion_residuals=residuals))
        moved = field_moves(inputs, residuals, config, args.moved_pixels)
        masks = {"rule": result.dynamic_mask, "moved": result.dynamic_mask * moved}
        for name, mask in masks.items():
            dynamic = selected_dynamic_mask(mask, result.source_index) > 0
            found[name].add(dynamic, movers)
            selected[name] += int(dynamic.sum())
        pixels += movers.numel()
    row = {"variant": variant.name}
    for name, prefix in (("rule", ""), ("moved", "moved_")):
        scores = found[name].result()
        row.update({prefix + key: float(scores[key]) for key in ("precision", "recall", "iou")})  # NaN: JSON null
        row[prefix + "share"] = selected[name] / pixels
    return row


def _bound_line(row: dict, moved_pixels: float) -> str:
    def scores(prefix):
        return (f"precision {row[prefix + 'precision']:.3f}  recall {row[prefix + 'recall']:.3f}  "
                f"IoU {row[prefix + 'iou']:.3f}  share {100 * row[prefix + 'share']:.1f} %")
    return f"{row['variant']:62s} {scores('')}  | moved > {moved_pixels:g} px: {scores('moved_')}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", required=True, help="training run folder or checkpoint file")
    parser.add_argument("--data", type=Path, required=True, help="`asanet synth` output the run trained on")
    parser.add_argument("--seed", type=int, required=True, help="the --seed the data was written with")
    parser.add_argument("--movers", type=int, default=SyntheticConfig.movers, help="its --movers")
    parser.add_argument("--sequence", default=None, help="held-out sequence (default: the last)")
    parser.add_argument("--snippets", type=int, default=24, help="held-out snippets, evenly spaced")
    parser.add_argument("--steps", type=int, default=200, help="Adam steps of each field fit")
    parser.add_argument("--lr", type=float, default=0.02, help="learning rate of the fit, metres")
    parser.add_argument("--pe-floor", type=float, default=0.02, help="ε_p of eq. 10 with a floor")
    parser.add_argument("--ge-floor", type=float, default=0.01, help="ε_g of eq. 10 with a floor")
    parser.add_argument("--sparsity", type=float, default=1.0, help="λ_sp of the regularised variant")
    parser.add_argument("--group", type=float, default=0.02, help="group smoothness of the regularised variant")
    parser.add_argument("--moved-pixels", type=float, default=1.0,
                        help="also score M_dynamic where the field moves a pixel more than this from the rigid warp")
    parser.add_argument("--only", default="", help="fit only the variants whose name contains this text")
    parser.add_argument("--json", type=Path, default=None, help="write the result here")
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    sequence = args.sequence or sorted(p.name for p in (args.data / "sequences").iterdir())[-1]
    generated = held_out_sequence(args.data, sequence, args.seed, args.movers)
    model = load_model(args.checkpoint)
    dataset = KittiOdometryDataset(args.data, [sequence], size=model.size)
    indices = evenly_spaced(len(dataset), args.snippets)
    eta = model.config.objective.eta
    bound = true_correspondence_bound(model, dataset, generated, indices, eta, args.pe_floor)
    print(f"true correspondence, {bound['mover_pixels']} mover pixels: rigid error median {bound['rigid_median']:.4f}, "
          f"true {bound['true_median']:.4f}; rigid > {eta} x true on {bound['recall']:.3f} "
          f"({bound['recall_with_floor']:.3f} with the floor {args.pe_floor})")
    displacement = residual_displacement(model, dataset, generated, indices)
    for name, row in displacement.items():
        print(f"movers' flow beyond the rigid warp, {name}'s depth and ego-motion: median {row['median_px']:.2f} px, "
              f"90th percentile {row['p90_px']:.1f} px; within 1 px {row['within_1px']:.3f}, "
              f"beyond 2 px {row['beyond_2px']:.3f}")
    rows = []
    for variant in (variant for variant in VARIANTS if args.only in variant.name):
        rows.append(fitted_field_bound(model, dataset, indices, variant, args))
        print(_bound_line(rows[-1], args.moved_pixels), flush=True)
    if args.json is not None:
        write_json_atomic(args.json, {"true_correspondence": bound, "residual_displacement": displacement,
                                      "fitted": rows, "arguments": {
            key: str(value) for key, value in vars(args).items()}})
    return 0


if __name__ == "__main__":
    sys.exit(main())
