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
   (``λ_G = 0``: its test in eq. 10 and its loss).

    PYTHONPATH=python .venv/bin/python benchmarks/moving_object_bounds.py --checkpoint RUN --data D --seed 7

``--seed`` (and ``--movers``) must be those ``asanet synth`` wrote ``D`` with: the sequence is
rendered again and checked against the stored depth. ``--json PATH`` keeps the result.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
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
from asanet.networks.system import run_networks
from asanet.train.data import evenly_spaced

#: Fitted-field variants: (name, grid divisor, fit on the true movers only, keep the geometric test, regularised).
VARIANTS = (
    ("per pixel, movers only, both tests", 1, True, True, False),
    ("1/8 grid, movers only, both tests", 8, True, True, False),
    ("per pixel, movers only, photometric test", 1, True, False, False),
    ("1/8 grid, movers only, photometric test", 8, True, False, False),
    ("per pixel, everywhere, both tests", 1, False, True, False),
    ("1/8 grid, everywhere, both tests", 8, False, True, False),
    ("1/8 grid, everywhere, photometric test", 8, False, False, False),
    ("1/8 grid, everywhere, photometric test, sparse + group-smooth", 8, False, False, True),
)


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


def true_correspondence_error(batch: dict, generated: SyntheticSequence, target: int, ssim_weight: float):
    """``(H, W)`` photometric error of the true correspondence (minimum over both sources; inf off the movers)."""
    errors = []
    for source, key in ((target - 1, "image_prev"), (target + 1, "image_next")):
        coords = torch.from_numpy(generated.mover_correspondence(target, source)).float()
        height, width = coords.shape[:2]
        grid = torch.stack([2 * coords[..., 0] / (width - 1) - 1, 2 * coords[..., 1] / (height - 1) - 1], -1)
        warped = F.grid_sample(batch[key], torch.nan_to_num(grid, 0.0)[None], align_corners=True,
                               padding_mode="border")
        error = ops.photometric_error(warped, batch["image"], ssim_weight)[0, 0]
        errors.append(torch.where(torch.isfinite(grid).all(-1), error, torch.full_like(error, float("inf"))))
    return torch.stack(errors).amin(0)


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
        true = true_correspondence_error(batch, generated, target, objective.config.ssim_weight)
        seen = movers & torch.isfinite(true)
        rigid_errors.append(rigid[seen])
        true_errors.append(true[seen])
    rigid, true = torch.cat(rigid_errors), torch.cat(true_errors)
    return {"mover_pixels": int(rigid.numel()), "rigid_median": float(rigid.median()),
            "true_median": float(true.median()), "recall": float((rigid > eta * true).float().mean()),
            "recall_with_floor": float((rigid + pe_floor > eta * (true + pe_floor)).float().mean())}


def fit_field(objective: Objective, inputs: ObjectiveInputs, movers: torch.Tensor, grid: int, only_movers: bool,
              steps: int, lr: float) -> list:
    """Per source, the residual ``(B, 6, H, W)`` (translation only) fit by Adam on the phase-2 objective."""
    batch, _, height, width = inputs.target.shape
    free = [torch.zeros(batch, 3, height // grid, width // grid, requires_grad=True) for _ in inputs.sources]
    where = movers.to(inputs.target.dtype) if only_movers else 1.0

    def residuals():
        full = [F.interpolate(f, size=(height, width), mode="bilinear", align_corners=False) if grid > 1 else f
                for f in free]
        return [[torch.cat([torch.zeros_like(t), t * where], 1)] for t in full]

    optimiser = torch.optim.Adam(free, lr=lr)
    for _ in range(steps):
        loss = objective.compute(2, replace(inputs, motion_residuals=residuals())).loss
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        return residuals()


def fitted_field_bound(model, dataset, indices, variant, args) -> dict:
    """``M_dynamic`` of the phase-3 rule on fields fit per batch, against the true movers."""
    name, grid, only_movers, geometric, regularised = variant
    config = replace(model.config.objective, num_scales=1, auto_mask=True, auto_select_pe_floor=args.pe_floor,
                     auto_select_ge_floor=args.ge_floor)
    if not geometric:
        config = replace(config, geometric_weight=0.0)
    if regularised:
        config = replace(config, motion_sparsity_weight=args.sparsity, motion_group_smoothness_weight=args.group)
    objective, found, selected, pixels = Objective(config), MaskMetricAccumulator(), 0, 0
    for batch in DataLoader(Subset(dataset, list(indices)), batch_size=8):
        with torch.no_grad():
            outputs = run_networks(model.system, batch, 3, with_source_depth=objective.uses_geometric, augmented=False)
        inputs, movers = ObjectiveInputs.of_batch(batch, outputs), batch["dynamic_mask_gt"] > 0
        residuals = fit_field(objective, inputs, movers, grid, only_movers, args.steps, args.lr)
        with torch.no_grad():
            result = objective.compute(3, replace(inputs, motion_residuals=residuals))
        dynamic = selected_dynamic_mask(result.dynamic_mask, result.source_index) > 0
        found.add(dynamic, movers)
        selected, pixels = selected + int(dynamic.sum()), pixels + dynamic.numel()
    scores = found.result()
    return {"variant": name, **{key: float(scores[key]) for key in ("precision", "recall", "iou")},
            "share": selected / pixels}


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
    rows = []
    for variant in VARIANTS:
        rows.append(fitted_field_bound(model, dataset, indices, variant, args))
        row = rows[-1]
        print(f"{row['variant']:62s} precision {row['precision']:.3f}  recall {row['recall']:.3f}  "
              f"IoU {row['iou']:.3f}  share {100 * row['share']:.1f} %", flush=True)
    if args.json is not None:
        write_json_atomic(args.json, {"true_correspondence": bound, "fitted": rows, "arguments": {
            key: str(value) for key, value in vars(args).items()}})
    return 0


if __name__ == "__main__":
    sys.exit(main())
