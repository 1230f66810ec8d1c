"""The training loop: phases, epochs, steps, validation, checkpoints, logs (docs/method.md, training).

One Adam optimiser over every parameter lives through the whole run, so **its state is kept
across phases**: a part frozen in phase 2 has no gradient there (``zero_grad(set_to_none=True)``),
Adam skips it, and phase 3 continues from its phase-1 moments. The learning rate is
``optim.learning_rate`` and drops by ``optim.lr_decay_factor`` for the last
``optim.lr_decay_epochs`` epochs of the run (the paper: after 15 of each component's 20 epochs);
the scheduler steps after the optimiser, at epoch ends.

Run folder (``logging.out``): ``config.yaml`` (the resolved configuration), ``log.jsonl`` (one
JSON object per logged step and per validation), ``metrics.json`` (every validation, the first
one on the untrained networks), ``checkpoints/last.pt``. With ``schedule.max_minutes`` the budget
is split over the epochs in proportion (epoch ``k`` of ``E`` ends at the latest
``(k + 1) / E`` of the way through); the run ends with a validation and a checkpoint.

Several processes: launched by ``torchrun``, each takes ``batch_size / world_size`` snippets of
a :class:`~asanet.train.data.ResumableSampler` share, gradients are averaged by
:class:`~torch.nn.parallel.DistributedDataParallel` (``gloo`` on CPU, ``nccl`` on GPU);
rank 0 alone writes files. BatchNorm statistics are per process (as with plain DDP).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Optional

import torch
import torch.distributed as dist
from torch.utils.data import DataLoader
from tqdm import tqdm

from .._atomic import write_json_atomic, write_text_atomic
from ..losses import Objective
from ..networks.system import DepthMotionSystem, resolve_precision, run_networks
from .checkpoint import (
    RESUME_KEYS,
    capture_rng_state,
    check_same_config,
    checkpoint_path,
    load_checkpoint,
    restore_rng_state,
    save_checkpoint,
)
from .config import OptimConfig, TrainConfig, config_to_dict, identity_of
from .data import ResumableSampler, build_datasets, evenly_spaced, loaded_batches
from .validation import validate, validation_headline


def _copy_tensors(value):
    """A copy of nested dicts/lists whose tensors are cloned (a snapshot that training cannot change)."""
    if isinstance(value, torch.Tensor):
        return value.detach().clone()
    if isinstance(value, dict):
        return {key: _copy_tensors(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_copy_tensors(item) for item in value)
    return value


def adam_optimizer(system: DepthMotionSystem, optim: OptimConfig) -> torch.optim.Adam:
    """The run's Adam: every parameter at ``optim.learning_rate``, the ego-motion decoder at that
    times ``optim.ego_motion_lr_factor`` and the motion-field decoder times
    ``optim.motion_field_lr_factor``. PyTorch's fused implementation: one pass over each tensor
    instead of about ten elementwise ones, as Adam over some 30 M parameters is bound by memory
    traffic (its time a step: docs/performance.md, training step)."""
    ego_motion = list(system.motion_net.ego_motion_decoder.parameters())
    field_decoder = getattr(system.motion_net, "motion_field_decoder", None)
    field = list(field_decoder.parameters()) if field_decoder is not None else []
    own_groups = {id(p) for p in ego_motion + field}
    groups = [
        {"params": [p for p in system.parameters() if id(p) not in own_groups]},
        {"params": ego_motion, "lr": optim.learning_rate * optim.ego_motion_lr_factor},
    ]
    if field:
        groups.append({"params": field, "lr": optim.learning_rate * optim.motion_field_lr_factor})
    optimizer = torch.optim.Adam(groups, lr=optim.learning_rate, betas=tuple(optim.betas), fused=True)
    optimizer.register_step_pre_hook(_gradients_in_parameter_layout)
    return optimizer


def _gradients_in_parameter_layout(optimizer: torch.optim.Optimizer, args, kwargs) -> None:
    """Before each step: every gradient in its parameter's memory layout. The fused CPU Adam of
    torch 2.13 reads a gradient in its parameter's memory order, so a gradient with other strides
    (a contiguous gradient of a channels-last weight, set by hand) would be applied scrambled
    (tests/train/test_precision.py shows both). Autograd already gives gradients their
    parameter's layout; any other is copied into it here."""
    for group in optimizer.param_groups:
        for parameter in group["params"]:
            gradient = parameter.grad
            if gradient is not None and gradient.stride() != parameter.stride():
                parameter.grad = torch.empty_like(parameter).copy_(gradient)


class TrainingDiverged(ValueError):
    """A loss term or a gradient became NaN or infinite; the message names the step and term.

    A ``ValueError`` (a value out of its domain), so that the command prints it as one line.
    """


class RunFolderError(ValueError):
    """The run folder cannot be used as asked (it holds another run, or is not writable)."""


def _distributed_context(device: str) -> tuple[int, int]:
    """``(rank, world_size)``, initialising the process group under ``torchrun``."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return 0, 1
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return dist.get_rank(), dist.get_world_size()


class Trainer:
    """Trains DepthNet and MotionNet (or the PoseNet baseline) per a :class:`TrainConfig`.

    Args:
        config: the configuration (``config.data.root`` must be set).
        resume: a checkpoint to continue from (its configuration must match, see
            :func:`~asanet.train.config.identity_of`), or None for a new run.
        overwrite: allow a new run in a folder that already holds one.
    """

    def __init__(self, config: TrainConfig, resume: Optional[os.PathLike] = None, overwrite: bool = False) -> None:
        if not isinstance(config, TrainConfig):
            raise TypeError(f"config must be a TrainConfig, got {type(config).__name__}")
        if not config.data.root:
            raise ValueError("data.root is not set: pass --data DIR (a folder in the KITTI odometry layout)")
        # model.precision "auto" becomes what runs here, so the saved configuration (and a
        # resume's comparison with it) names the precision the run trained in.
        precision = resolve_precision(config.model.precision, torch.device(config.device))
        if precision != config.model.precision:
            config = dataclasses.replace(config, model=dataclasses.replace(config.model, precision=precision))
        self.config = config
        self.config_dict = config_to_dict(config)
        self.rank, self.world_size = _distributed_context(config.device)
        if config.optim.batch_size % self.world_size:
            raise ValueError(
                f"optim.batch_size {config.optim.batch_size} must be a multiple of the {self.world_size} processes"
            )
        self.device = self._training_device(config.device)
        self.out = Path(config.logging.out)
        self.resume_path = Path(resume) if resume is not None else None
        self._prepare_folder(overwrite)

        torch.manual_seed(config.seed)
        self.train_set, self.val_set = build_datasets(config.data, config.seed)
        self.val_indices = evenly_spaced(len(self.val_set), config.data.val_max_snippets) if self.val_set else []
        self.objective = Objective(config.objective)
        self.system = self._build_system()
        self.optimizer = adam_optimizer(self.system, config.optim)
        self._plan_schedule()
        self.sampler = ResumableSampler(len(self.train_set), config.seed, self.rank, self.world_size)
        self.step = 0  # optimiser steps done
        self.epoch = 0  # global epoch index over all phases
        self.epoch_step = 0  # steps done in the current epoch
        self.validations: list[dict] = []
        self.elapsed_before = 0.0
        self.started = time.perf_counter()  # reset by run(); elapsed times count from it
        self._writer: Optional[threading.Thread] = None  # the checkpoint being written, if any
        self._writer_error: Optional[BaseException] = None
        if self.resume_path is not None:
            self._load(self.resume_path)
        # Only now, with the data, the networks and the checkpoint accepted, is the folder
        # written: a run refused for a bad input changes no file there.
        self._write_folder()

    def _training_device(self, device: str) -> torch.device:
        """``device`` as torch names it; under ``torchrun`` on CUDA, this process's GPU."""
        device = torch.device(device)
        if device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("device 'cuda' was asked for but torch sees no CUDA device")
        if device.type == "cuda" and self.world_size > 1:
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
            torch.cuda.set_device(device)
        return device

    def _build_system(self) -> DepthMotionSystem:
        """The networks of ``config.model`` on the device (ImageNet encoders where ``model.pretrained``
        names a file)."""
        model = self.config.model
        system = DepthMotionSystem.from_config(model)
        if model.pretrained:
            system.depth_net.load_pretrained(model.pretrained)
            system.motion_net.load_pretrained(model.pretrained)
        return system.to(self.device)

    def _plan_schedule(self) -> None:
        """The phases' epochs, the per-process batch, and the learning rate's drop for the last
        ``optim.lr_decay_epochs`` epochs (the scheduler steps at epoch ends)."""
        schedule, optim = self.config.schedule, self.config.optim
        self.plan = list(zip(schedule.phases, schedule.epochs_per_phase))
        self.total_epochs = sum(schedule.epochs_per_phase)
        decay_start = self.total_epochs - optim.lr_decay_epochs
        factor = optim.lr_decay_factor
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda epoch: factor if epoch >= decay_start else 1.0
        )
        self.per_process_batch = optim.batch_size // self.world_size

    # --- files -----------------------------------------------------------------------------
    def _prepare_folder(self, overwrite: bool) -> None:
        """Refuses a folder that already holds a run (unless resuming or ``overwrite``); writes nothing."""
        if self.rank != 0:
            return
        if not str(self.config.logging.out).strip():
            raise RunFolderError("logging.out is empty: pass --out DIR, the run folder")
        existing = checkpoint_path(self.out)
        if self.resume_path is None and existing.exists() and not overwrite:
            raise RunFolderError(
                f"{self.out} already holds a run ({existing}); pass --resume {existing} to "
                "continue it, another --out, or --overwrite to start again there"
            )

    def _write_folder(self) -> None:
        """Creates the run folder with ``config.yaml`` (and an empty ``log.jsonl`` for a new run)."""
        if self.rank != 0:
            return
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise RunFolderError(f"cannot create the run folder {self.out}: {error}") from error
        import yaml

        write_text_atomic(self.out / "config.yaml", yaml.safe_dump(self.config_dict, sort_keys=False))
        if self.resume_path is None:
            write_text_atomic(self.out / "log.jsonl", "")

    def _log(self, record: dict) -> None:
        if self.rank != 0:
            return
        from .._atomic import json_safe

        with open(self.out / "log.jsonl", "a", encoding="utf-8") as handle:
            handle.write(json.dumps(json_safe(record), allow_nan=False) + "\n")

    def _write_metrics(self) -> None:
        if self.rank == 0:
            write_json_atomic(self.out / "metrics.json", {"validations": self.validations})

    # --- checkpoints -----------------------------------------------------------------------
    def _state(self) -> dict:
        return {
            "config": self.config_dict,
            "models": {"system": self.system.state_dict()},
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "phase": self._phase_of(self.epoch),
            "epoch": self.epoch,
            "step": self.step,
            "sampler": {"epoch": self.epoch, "epoch_step": self.epoch_step},
            "rng": capture_rng_state(),
            "metrics": {"validations": self.validations},
            "elapsed_s": self.elapsed_before + (time.perf_counter() - self.started),
            "camera": self.train_set.camera,  # the training intrinsics at the network input (data.build_datasets)
        }

    def save(self, wait: bool = False) -> Path:
        """Writes ``checkpoints/last.pt`` atomically (rank 0) and returns its path.

        The state is copied at once and written by a background thread, so training goes on
        while the file is serialised and flushed to disk (seconds for a few hundred MB); the next
        save, and the end of the run, wait for it and raise any error it met. ``wait`` waits now.
        """
        path = checkpoint_path(self.out)
        if self.rank != 0:
            return path
        self.wait_for_checkpoint()
        snapshot = _copy_tensors(self._state())

        def write() -> None:
            try:
                save_checkpoint(path, snapshot)
            except BaseException as error:  # re-raised in the training thread
                self._writer_error = error

        self._writer = threading.Thread(target=write, name="asanet-checkpoint", daemon=False)
        self._writer.start()
        if wait:
            self.wait_for_checkpoint()
        return path

    def wait_for_checkpoint(self) -> None:
        """Waits for a checkpoint being written; raises the error it met, if any."""
        if self._writer is not None:
            self._writer.join()
            self._writer = None
        error = self._writer_error
        if error is not None:
            self._writer_error = None
            raise error

    def _load(self, path: Path) -> None:
        state = load_checkpoint(path, map_location=self.device, required_keys=RESUME_KEYS)
        check_same_config(identity_of(state["config"]), identity_of(self.config_dict), path)
        self.system.load_state_dict(state["models"]["system"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.step, self.epoch = int(state["step"]), int(state["epoch"])
        self.epoch_step = int(state["sampler"]["epoch_step"])
        self.validations = list(state.get("metrics", {}).get("validations", []))
        self.elapsed_before = float(state.get("elapsed_s", 0.0))
        restore_rng_state(state["rng"])

    # --- the schedule ----------------------------------------------------------------------
    def _phase_of(self, epoch: int) -> int:
        done = 0
        for phase, epochs in self.plan:
            done += epochs
            if epoch < done:
                return phase
        return self.plan[-1][0]

    def _steps_in_epoch(self) -> int:
        steps = math.ceil(len(self.sampler.share()) / self.per_process_batch)
        limit = self.config.schedule.max_steps_per_epoch
        return min(steps, limit) if limit else steps

    def _validate(self, label: str, phase: int) -> Optional[dict]:
        """Validates after ``phase`` (the phase of the epoch just ended, or the first one)."""
        if not (self.config.logging.validate and self.val_set is not None):
            return None
        started = time.perf_counter()
        summary = validate(self.system, self.config.objective, self.val_set, self.val_indices, self.device)
        summary.update(
            {
                "label": label,
                "phase": phase,
                "epoch": self.epoch,
                "step": self.step,
                "elapsed_s": self.elapsed_before + (time.perf_counter() - self.started),
                "validation_s": time.perf_counter() - started,
            }
        )
        self.validations.append(summary)
        self._log({"event": "validation", **{k: v for k, v in summary.items() if k != "depth"}})
        self._write_metrics()
        return summary

    def model_for(self, phase: int):
        """Configures the system for ``phase``; returns it, wrapped in DDP when there are several processes."""
        self.system.configure_phase(phase)
        if self.world_size > 1:
            from torch.nn.parallel import DistributedDataParallel

            device_ids = [self.device.index] if self.device.type == "cuda" else None
            return DistributedDataParallel(self.system, device_ids=device_ids)
        return self.system

    # --- one step --------------------------------------------------------------------------
    def _where_next(self) -> str:
        """The step about to run, as errors name it: ``step 3 (phase 1, epoch 2)``."""
        return f"step {self.step + 1} (phase {self._phase_of(self.epoch)}, epoch {self.epoch + 1})"

    def compute_gradients(self, model, batch: dict, phase: int):
        """Forward and backward of one batch (gradients averaged over processes by DDP).

        Returns the :class:`~asanet.losses.ObjectiveResult` and the global gradient norm after
        clipping; raises :class:`TrainingDiverged` naming the step and the term or parameter when
        the loss or a gradient is not finite.
        """
        batch = {key: value.to(self.device, non_blocking=True) for key, value in batch.items()}
        schedule = self.config.schedule
        use_auto_mask = (
            self.config.objective.auto_mask
            and self.step >= schedule.auto_mask_warmup_steps
            and phase in schedule.auto_mask_phases
        )
        outputs = run_networks(model, batch, phase, with_source_depth=self.objective.uses_geometric)
        result = self.objective.of_batch(phase, batch, outputs, auto_mask=use_auto_mask)
        where = f"step {self.step + 1} (phase {phase}, epoch {self.epoch + 1})"
        if not torch.isfinite(result.loss):
            bad = [name for name, value in result.terms.items() if not torch.isfinite(value)] or ["total"]
            raise TrainingDiverged(f"{where}: loss term {', '.join(bad)} is {float(result.loss.detach())}")
        self.optimizer.zero_grad(set_to_none=True)
        result.loss.backward()
        parameters = [p for p in self.system.parameters() if p.grad is not None]
        clip = self.config.optim.grad_clip_norm
        norm = torch.nn.utils.clip_grad_norm_(parameters, clip if clip > 0 else float("inf"))
        if not torch.isfinite(norm):
            bad = next(
                (
                    name
                    for name, p in self.system.named_parameters()
                    if p.grad is not None and not torch.isfinite(p.grad).all()
                ),
                "?",
            )
            raise TrainingDiverged(f"{where}: the gradient of {bad} is not finite")
        return result, norm

    def train_step(self, model, batch: dict, phase: int) -> dict:
        """One optimiser step on a batch; returns the logged values. Raises :class:`TrainingDiverged`."""
        result, norm = self.compute_gradients(model, batch, phase)
        self.optimizer.step()
        values = {name: float(value) for name, value in result.terms.items()}
        values.update(
            loss=float(result.loss.detach()),
            grad_norm=float(norm),
            auto_mask=result.used_auto_mask,
            masked_fraction=float(1.0 - result.auto_mask.mean()),
            dynamic_fraction=float(result.dynamic_mask.float().mean()),
        )
        return values

    # --- the run ---------------------------------------------------------------------------
    def run(self) -> dict:
        """Trains until the plan (or the time budget) ends; returns the last validation."""
        self.started = time.perf_counter()
        first_epoch = self.epoch
        if not self.validations:
            self._validate("untrained", self._phase_of(self.epoch))
        last_summary = self.validations[-1] if self.validations else None
        model, model_phase = None, None
        while self.epoch < self.total_epochs:
            phase = self._phase_of(self.epoch)
            if phase != model_phase:  # (re)configure, and wrap in DDP, once per phase
                model, model_phase = self.model_for(phase), phase
            stopped_by_budget = self.run_epoch(model, phase, self._epoch_deadline(first_epoch))
            summary = self.end_epoch(phase, stopped_by_budget)
            if summary is not None:
                last_summary = summary
        self.wait_for_checkpoint()
        self._write_metrics()
        return last_summary or {}

    def _epoch_deadline(self, first_epoch: int) -> Optional[float]:
        """When the current epoch must end under ``schedule.max_minutes`` (a ``perf_counter``
        time), or None without a budget: epoch ``k`` of the ``E`` this run trains ends at the
        latest ``(k + 1) / E`` of the way through."""
        budget = self.config.schedule.max_minutes * 60.0
        if budget <= 0:
            return None
        share = (self.epoch + 1 - first_epoch) / (self.total_epochs - first_epoch)
        return self.started + budget * share

    def _epoch_loader(self) -> DataLoader:
        """The current epoch's batches, from the step it is at (a resumed epoch skips the steps done)."""
        self.sampler.set_epoch(self.epoch, start=self.epoch_step * self.per_process_batch)
        return DataLoader(
            self.train_set,
            batch_size=self.per_process_batch,
            sampler=self.sampler,
            num_workers=self.config.data.workers,
            drop_last=False,
            persistent_workers=False,
        )

    def _progress_bar(self, phase: int, steps: int) -> Optional[tqdm]:
        """The epoch's progress bar on stderr (rank 0 with ``logging.progress``), or None."""
        if not (self.config.logging.progress and self.rank == 0):
            return None
        return tqdm(
            total=steps,
            initial=self.epoch_step,
            desc=f"phase {phase} epoch {self.epoch + 1}/{self.total_epochs}",
            file=sys.stderr,
            mininterval=1.0,
            dynamic_ncols=True,
            leave=True,
        )

    def run_epoch(self, model, phase: int, deadline: Optional[float]) -> bool:
        """Trains the current epoch from ``epoch_step`` to its last step, logging and saving as
        configured; returns whether the time budget (``deadline``) ended it early."""
        loader = self._epoch_loader()
        steps = self._steps_in_epoch()
        bar = self._progress_bar(phase, steps)
        window_start, window_steps = time.perf_counter(), 0
        data_started = time.perf_counter()
        try:
            for batch in loaded_batches(loader, self._where_next):
                if self.epoch_step >= steps:
                    break
                data_time = time.perf_counter() - data_started
                step_started = time.perf_counter()
                values = self.train_step(model, batch, phase)
                step_time = time.perf_counter() - step_started
                self.step += 1
                self.epoch_step += 1
                window_steps += 1
                rate = window_steps / max(time.perf_counter() - window_start, 1e-9)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix_str(f"loss {values['loss']:.4f}, {rate:.2f} steps/s", refresh=False)
                self.log_step(phase, values, {"data_s": data_time, "step_s": step_time, "steps_per_s": rate})
                self._save_within_epoch(steps)
                if deadline is not None and time.perf_counter() >= deadline:
                    return True
                if self.epoch_step >= steps:  # (max_steps_per_epoch) before loading a batch not used
                    break
                data_started = time.perf_counter()
        finally:
            if bar is not None:
                bar.close()
        return False

    def log_step(self, phase: int, values: dict, timing: dict) -> None:
        """Appends the step just done to ``log.jsonl`` every ``logging.log_every`` steps."""
        if self.step % self.config.logging.log_every != 0:
            return
        self._log(
            {
                "event": "step",
                "step": self.step,
                "phase": phase,
                "epoch": self.epoch + 1,
                "lr": self.optimizer.param_groups[0]["lr"],
                **values,
                **timing,
                "elapsed_s": self.elapsed_before + (time.perf_counter() - self.started),
            }
        )

    def _save_within_epoch(self, steps: int) -> None:
        """A checkpoint every ``logging.checkpoint_every`` steps, but not at the epoch's last
        step: :meth:`end_epoch` saves there, after the epoch's validation."""
        every = self.config.logging.checkpoint_every
        if every and self.step % every == 0 and self.epoch_step < steps:
            self.save()

    def end_epoch(self, phase: int, stopped_by_budget: bool) -> Optional[dict]:
        """Closes the epoch just trained in ``phase``: the learning-rate schedule steps, the
        networks are validated (the summary is returned, or None without validation) and the
        run is saved."""
        self.scheduler.step()
        self.epoch += 1
        self.epoch_step = 0
        summary = self._validate(f"epoch {self.epoch}" + (" (time budget)" if stopped_by_budget else ""), phase)
        if summary is not None and self.rank == 0:
            print(
                f"[train] phase {phase} epoch {self.epoch}/{self.total_epochs}: {validation_headline(summary)}",
                file=sys.stderr,
                flush=True,
            )
        self.save()
        return summary


def train(config: TrainConfig, resume: Optional[os.PathLike] = None, overwrite: bool = False) -> dict:
    """Runs :class:`Trainer` and returns the last validation.

    A checkpoint still being written when the run stops (also by an error, e.g.
    :class:`TrainingDiverged`) is finished first, so the last good one is always complete.
    """
    trainer = None
    try:
        trainer = Trainer(config, resume=resume, overwrite=overwrite)
        return trainer.run()
    finally:
        if trainer is not None:
            trainer.wait_for_checkpoint()
        if dist.is_initialized():
            dist.destroy_process_group()
