"""Learning curves of the motion-field options from one shared phase 1 (docs/training.md, moving objects).

Trains the configuration as it is through its whole schedule, keeping its state at the end of
phase 1; then every variant continues that state (networks, optimiser moments, step, epoch,
sampler position, random state) under its own options through phases 2 and 3. So the variants
differ only where their options act, not by the noise of their own phase 1. Prints, per variant
and validation, the held-out static AbsRel and ``M_dynamic``'s IoU, precision and share.

    PYTHONPATH=python .venv/bin/python benchmarks/moving_object_variants.py --out DIR -- \\
        --data D --config small --set schedule.max_steps_per_epoch=80

Everything after ``--`` is ``asanet train``'s arguments (except ``--out`` and ``--resume``); each
run's folder is ``DIR/<variant>``, the table is kept in ``DIR/curves.json``. ``--variants``
picks some of :data:`VARIANTS` by name. Parameters whose shape a variant changes (the field
decoder's last layer under ``model.motion_field: translation``) keep that variant's
initialisation; phase 1 never trains them.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from asanet import cli
from asanet._atomic import write_json_atomic
from asanet.train.checkpoint import checkpoint_path, load_checkpoint, restore_rng_state
from asanet.train.commands import resolve_config
from asanet.train.trainer import Trainer

FLOORS = ("objective.auto_select_pe_floor=0.02", "objective.auto_select_ge_floor=0.01")

#: Variant name -> its ``--set`` overrides on the configuration (``as_it_is`` is the base run).
VARIANTS = {
    "as_it_is": (),
    "floors": FLOORS,
    "sparse_translation": ("model.motion_field=translation", "model.motion_field_translation_scale=1.0",
                           "objective.motion_sparsity_weight=1.0", "objective.motion_group_smoothness_weight=0.02",
                           *FLOORS),
    "fast_translation": ("model.motion_field=translation", "model.motion_field_translation_scale=0.1",
                         "optim.motion_field_lr_factor=3", "schedule.auto_mask_phases=[3]", *FLOORS),
    "fast_clipped": ("optim.motion_field_lr_factor=3", "optim.grad_clip_norm=1.0", *FLOORS),
}
PHASE1_STATE = "phase1.pt"


class BaseRun(Trainer):
    """The whole schedule; at the end of phase 1 a copy of its checkpoint is kept as ``phase1.pt``."""

    def end_epoch(self, phase: int, stopped_by_budget: bool):
        summary = super().end_epoch(phase, stopped_by_budget)
        phase1_epochs = sum(epochs for number, epochs in self.plan if number == 1)
        if phase == 1 and self.epoch == phase1_epochs:
            self.wait_for_checkpoint()
            shutil.copy(checkpoint_path(self.out), Path(self.out) / PHASE1_STATE)
        return summary


def continue_from(trainer: Trainer, state: dict) -> list:
    """Puts ``state`` (a checkpoint of the base run) into ``trainer``, keeping its own learning
    rates and its own initialisation of parameters whose shape differs; returns their names."""
    own = trainer.system.state_dict()
    saved = {key: value for key, value in state["models"]["system"].items()
             if key in own and own[key].shape == value.shape}
    trainer.system.load_state_dict(saved, strict=False)
    rates = [group["initial_lr"] for group in trainer.optimizer.param_groups]  # before the schedule's factor
    trainer.optimizer.load_state_dict(state["optimizer"])
    trainer.scheduler.load_state_dict(state["scheduler"])
    for group, rate in zip(trainer.optimizer.param_groups, rates):  # the schedule's factor now, on this run's rates
        group["lr"], group["initial_lr"] = group["lr"] * rate / group["initial_lr"], rate
    trainer.scheduler.base_lrs = rates
    trainer.step, trainer.epoch = int(state["step"]), int(state["epoch"])
    trainer.epoch_step = int(state["sampler"]["epoch_step"])
    trainer.validations = list(state["metrics"]["validations"])
    trainer.elapsed_before = float(state["elapsed_s"])
    restore_rng_state(state["rng"])
    return sorted(set(own) - set(saved))


def variant_config(train_args: list, out: Path, overrides) -> object:
    """The training configuration of ``asanet train TRAIN_ARGS --out OUT --set OVERRIDE ...``."""
    sets = [item for override in overrides for item in ("--set", override)]
    return resolve_config(cli.build_parser().parse_args(["train", *train_args, "--out", str(out), "--quiet", *sets]))


def curve(trainer: Trainer) -> list:
    """The run's validations: step, phase, static AbsRel and ``M_dynamic``'s scores and share."""
    keys = ("step", "phase", "abs_rel_static", "dynamic_iou", "dynamic_precision", "dynamic_share", "movers_share",
            "cosine_prev", "cosine_next", "attention_iou")
    return [{key: _number(row.get(key)) for key in keys} for row in trainer.validations]


def _number(value):
    """``value``, with NaN (a precision where nothing was selected) as None."""
    return None if value is None or value != value else value


def _score(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" not in argv:
        raise SystemExit("pass asanet train's arguments after --, e.g. -- --data D --config small")
    split = argv.index("--")
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder of the runs and curves.json")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated names (as_it_is first)")
    args, train_args = parser.parse_args(argv[:split]), argv[split + 1:]
    names = [name.strip() for name in args.variants.split(",") if name.strip()]
    unknown = [name for name in names if name not in VARIANTS]
    if unknown or "as_it_is" not in names:
        raise SystemExit(f"--variants: unknown {unknown}; choose from {list(VARIANTS)}, including as_it_is")
    if any(flag in train_args for flag in ("--out", "--resume")):
        raise SystemExit("--out and --resume are this script's to set; leave them out after --")
    base = BaseRun(variant_config(train_args, args.out / "as_it_is", ()), overwrite=True)
    base.run()
    curves = {"as_it_is": curve(base)}
    state = load_checkpoint(args.out / "as_it_is" / PHASE1_STATE, map_location="cpu")
    for name in (name for name in names if name != "as_it_is"):
        trainer = Trainer(variant_config(train_args, args.out / name, VARIANTS[name]), overwrite=True)
        fresh = continue_from(trainer, state)
        print(f"{name}: continues step {trainer.step}" + (f"; its own initialisation of {fresh}" if fresh else ""),
              flush=True)
        trainer.run()
        curves[name] = curve(trainer)
    for name, rows in curves.items():
        for row in rows:
            print(f"{name:20s} step {row['step']:5d} phase {row['phase']}  static AbsRel {row['abs_rel_static']:.3f}  "
                  f"M_dynamic IoU {_score(row['dynamic_iou'])}  precision {_score(row['dynamic_precision'])}  "
                  f"share {100 * row['dynamic_share']:.1f} % (movers {100 * row['movers_share']:.1f} %)")
    write_json_atomic(args.out / "curves.json", {"train_args": train_args, "variants": {
        name: list(VARIANTS[name]) for name in curves}, "curves": curves})
    return 0


if __name__ == "__main__":
    sys.exit(main())
