"""The rows of an ablation: named configuration overlays on one base, and the training budget.

A row is a change of the base configuration (the ``small`` preset unless ``--config``): the
built-in rows follow the paper's Table 3 one part at a time (:data:`BUILTIN_ROWS`), and a user
adds one with a YAML file of the fields it changes (:func:`read_row_file`). Every row of an
ablation gets the same budget (:class:`Budget`): with a step budget of ``N`` steps each run
takes exactly ``N`` optimiser steps, split into epochs of equal length in the proportion of the
row's ``schedule.epochs_per_phase`` (:func:`fit_steps`); with a time budget each run takes
``schedule.max_minutes`` of wall time.

The one-phase rows (``monodepth2``, ``+geometric``, ``+asanet``) apply Monodepth2's auto-mask
from the step at which the base's schedule switches it on (the ``small`` preset: with phase 2),
so that the rows differ only in what they name (:func:`auto_mask_start_epoch`).
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from .._validation import read_text
from ..train.config import config_from_dict, config_to_dict, load_config

#: Fields the command sets for every run: a row file may not change them.
FIELDS_SET_BY_THE_COMMAND = ("data.root", "logging.out", "seed", "schedule.max_steps_per_epoch",
                             "schedule.max_minutes")

#: What a row's name may hold: it names the row's folder in ``--out``.
ROW_NAME = re.compile(r"[A-Za-z0-9_+.-]+")


@dataclass(frozen=True)
class Budget:
    """What every run of an ablation trains for: ``steps`` optimiser steps, or ``minutes`` of wall time.

    Exactly one of the two is given (> 0).
    """

    steps: Optional[int] = None
    minutes: Optional[float] = None

    def __post_init__(self) -> None:
        if (self.steps is None) == (self.minutes is None):
            raise ValueError("give one budget: --steps N or --minutes M (not both, not neither)")
        if self.steps is not None and (isinstance(self.steps, bool) or not isinstance(self.steps, int)
                                       or self.steps < 1):
            raise ValueError(f"--steps must be a whole number >= 1, got {self.steps!r}")
        if self.minutes is not None and not (isinstance(self.minutes, (int, float)) and math.isfinite(self.minutes)
                                             and self.minutes > 0):
            raise ValueError(f"--minutes must be a positive number, got {self.minutes!r}")

    def describe(self) -> str:
        return f"{self.steps} steps" if self.steps is not None else f"{self.minutes:g} minutes"


@dataclass(frozen=True)
class Row:
    """One row of the ablation: a name, a sentence, and how it changes the base.

    Attributes:
        name: what ``--rows`` calls it (also its folder in ``--out``).
        description: one sentence for the report.
        overlay: the base configuration (nested dicts of :func:`~asanet.train.config.config_to_dict`)
            -> the nested dicts of the fields the row changes.
        one_phase_auto_mask: the row is one phase long and applies the auto-mask from the step at
            which the base's schedule switches it on (see :func:`auto_mask_start_epoch`).
        source: where the row is defined (``"built-in"`` or the ``--row`` file).
    """

    name: str
    description: str
    overlay: Callable[[dict], dict] = field(compare=False)
    one_phase_auto_mask: bool = False
    source: str = "built-in"


def auto_mask_start_epoch(schedule: dict, objective: dict) -> Optional[int]:
    """The epoch of a schedule from which the auto-mask is on to the end, or None when it never is.

    Args:
        schedule: a ``schedule`` section (``phases``, ``epochs_per_phase``, ``auto_mask_phases``).
        objective: an ``objective`` section (``auto_mask``).

    Raises:
        ValueError: the auto-mask is on in some phase and off in a later one, which a one-phase
            run cannot repeat.
    """
    phases, masked = list(schedule["phases"]), set(schedule["auto_mask_phases"]) & set(schedule["phases"])
    if not objective["auto_mask"] or not masked:
        return None
    first = min(phases.index(phase) for phase in masked)
    if not set(phases[first:]) <= masked:
        raise ValueError(
            f"the base's auto-mask is on in phases {sorted(masked)} of {phases}, then off again: a one-phase row "
            "cannot apply it at the same steps (give a base whose auto-mask, once on, stays on)"
        )
    return sum(schedule["epochs_per_phase"][:first])


def _one_phase_row(pose_network: str, geometric: bool) -> Callable[[dict], dict]:
    """The overlay of a phase-1-only row: the base's epochs all in phase 1 (see :class:`Row`)."""

    def overlay(base: dict) -> dict:
        schedule = base["schedule"]
        changes: dict = {
            "model": {"pose_network": pose_network},
            "schedule": {"phases": [1], "epochs_per_phase": [sum(schedule["epochs_per_phase"])],
                         "auto_mask_phases": [1]},
        }
        if not geometric:
            changes["objective"] = {"geometric_weight": 0.0}
        return changes

    return overlay


def _paper_row(base: dict) -> dict:
    """The ``paper`` preset's objective, learning-rate schedule and phases at the base's size and batch."""
    paper = config_to_dict(load_config("paper"))
    optim_keys = ("learning_rate", "betas", "lr_decay_epochs", "lr_decay_factor", "grad_clip_norm",
                  "ego_motion_lr_factor")
    schedule_keys = ("phases", "epochs_per_phase", "auto_mask_phases", "auto_mask_warmup_steps")
    return {
        "objective": dict(paper["objective"]),
        "optim": {key: paper["optim"][key] for key in optim_keys},
        "schedule": {key: paper["schedule"][key] for key in schedule_keys},
    }


#: The built-in rows, in the order of the paper's Table 3 (each adds one part to the row before).
BUILTIN_ROWS: dict[str, Row] = {
    row.name: row
    for row in (
        Row("monodepth2", "Monodepth2: plain ResNet PoseNet, no geometric term, phase 1 only",
            _one_phase_row("resnet", geometric=False), one_phase_auto_mask=True),
        Row("+geometric", "+ the geometric consistency term (SC-SfMLearner), ResNet PoseNet, phase 1 only",
            _one_phase_row("resnet", geometric=True), one_phase_auto_mask=True),
        Row("+asanet", "+ the ASANet MotionNet encoder, ego-motion only, phase 1 only",
            _one_phase_row("asanet", geometric=True), one_phase_auto_mask=True),
        Row("full", "+ the motion field and auto-selecting: the base as it is (its three phases)",
            lambda base: {}),
        Row("paper", "the paper's objective, auto-mask, smoothness weights, phases and learning-rate schedule "
            "at the base's size and budget", _paper_row),
    )
}


def parse_row_argument(text: str) -> tuple[str, Path]:
    """``"fast=rows/fast.yaml"`` -> ``("fast", Path("rows/fast.yaml"))`` (a ``--row`` value).

    Raises:
        ValueError: not ``NAME=PATH``, a name a folder cannot have, or a built-in row's name.
    """
    name, separator, path = text.partition("=")
    if not separator or not name or not path.strip():
        raise ValueError(f"--row must look like NAME=PATH.yaml, got {text!r}")
    if not ROW_NAME.fullmatch(name) or name in (".", ".."):
        raise ValueError(f"--row {text}: a row name may hold letters, digits and _ + . - only, got {name!r}")
    if name in BUILTIN_ROWS:
        raise ValueError(f"--row {text}: {name!r} is a built-in row; give yours another name")
    return name, Path(path)


def _flatten(values: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    flat: dict = {}
    for key, value in values.items():
        if isinstance(value, dict) and value:
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def config_differences(old: dict, new: dict) -> list[tuple[str, object, object]]:
    """``(dotted key, old value, new value)`` of every field where two configurations differ, sorted."""
    old_flat, new_flat = _flatten(old), _flatten(new)
    return [(key, old_flat.get(key), new_flat.get(key)) for key in sorted(set(old_flat) | set(new_flat))
            if old_flat.get(key) != new_flat.get(key)]


def read_row_file(name: str, path: Path, base: dict) -> Row:
    """A user's row: the YAML file ``path`` of the fields it changes, checked against ``base``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a YAML mapping of sections, an unknown field, a value out of range, or a
            field the command sets (:data:`FIELDS_SET_BY_THE_COMMAND`); the message names
            ``--row NAME=PATH``.
    """
    import yaml

    where = f"--row {name}={path}"
    if not path.is_file():
        raise FileNotFoundError(f"{where}: file not found")
    try:
        changes = yaml.safe_load(read_text(path, "row file")) or {}
    except yaml.YAMLError as error:
        raise ValueError(f"{where}: not readable as YAML: {' '.join(str(error).split())}") from error
    if not isinstance(changes, dict):
        raise ValueError(f"{where}: expected a mapping of configuration sections, got {type(changes).__name__}")
    if not _flatten(changes):
        raise ValueError(f"{where}: changes no field (a row is the fields it changes on the base, e.g. "
                         "'objective: {geometric_weight: 0.0}')")
    reserved = sorted(set(_flatten(changes)) & set(FIELDS_SET_BY_THE_COMMAND))
    if reserved:
        raise ValueError(f"{where}: sets {', '.join(reserved)}, which the command sets for every run")
    try:
        resolved = config_to_dict(config_from_dict(merge(base, changes)))
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from error
    frozen = _as_resolved(changes, resolved)  # e.g. YAML's string "1e-5" as the number the configuration reads
    return Row(name, f"the base with the changes of {path}", lambda _base: copy.deepcopy(frozen), source=str(path))


def _as_resolved(changes: dict, resolved: dict) -> dict:
    """``changes`` with each value replaced by the one the resolved configuration holds for it."""
    return {key: _as_resolved(value, resolved[key]) if isinstance(value, dict) and value else resolved[key]
            for key, value in changes.items()}


def select_rows(names: list[str], user_rows: dict[str, Row]) -> list[Row]:
    """The rows ``--rows`` names, in its order.

    Raises:
        ValueError: an unknown or repeated name (the message lists the known rows).
    """
    known = {**BUILTIN_ROWS, **user_rows}
    if not names:
        raise ValueError(f"--rows: name at least one row; known rows: {', '.join(known)}")
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"--rows: row(s) {', '.join(repeated)} named twice")
    unknown = [name for name in names if name not in known]
    if unknown:
        extra = "" if user_rows else " (add your own with --row NAME=PATH.yaml)"
        raise ValueError(f"--rows: unknown row(s) {', '.join(unknown)}; known rows: {', '.join(known)}{extra}")
    unused = sorted(set(user_rows) - set(names))
    if unused:
        raise ValueError(f"--row {unused[0]}=...: defined but not selected; add it to --rows")
    return [known[name] for name in names]


def merge(base: dict, update: dict) -> dict:
    """``base`` with ``update``'s values put in, section by section (neither is changed)."""
    merged = copy.deepcopy(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def fit_steps(schedule: dict, optim: dict, steps: int, steps_per_pass: int) -> dict:
    """The schedule and learning-rate changes that make a run exactly ``steps`` optimiser steps.

    The run keeps its phases and their proportion of epochs: each of its ``E`` epochs becomes
    ``m`` epochs of ``steps / (E m)`` steps, with the smallest whole ``m`` for which an epoch fits
    into one pass over the training snippets; ``optim.lr_decay_epochs`` is scaled by ``m`` too,
    so the learning rate drops at the same fraction of the run.

    Args:
        schedule, optim: the row's ``schedule`` and ``optim`` sections.
        steps: the budget, ``N`` steps.
        steps_per_pass: the steps of one whole pass over the training snippets.

    Returns:
        ``{"schedule": {...}, "optim": {...}}`` changes, and ``"epochs_from_base_epoch"``: ``m``.

    Raises:
        ValueError: ``steps`` is not a multiple of ``E``.
    """
    epochs = sum(schedule["epochs_per_phase"])
    if steps % epochs:
        raise ValueError(f"--steps {steps} does not split into the {epochs} equal epochs of "
                         f"schedule.epochs_per_phase {schedule['epochs_per_phase']}")
    per_base_epoch = steps // epochs
    multiple = next(m for m in range(1, per_base_epoch + 1)
                    if per_base_epoch % m == 0 and per_base_epoch // m <= steps_per_pass)
    return {
        "schedule": {"epochs_per_phase": [e * multiple for e in schedule["epochs_per_phase"]],
                     "max_steps_per_epoch": per_base_epoch // multiple, "max_minutes": 0.0},
        "optim": {"lr_decay_epochs": optim["lr_decay_epochs"] * multiple},
        "epochs_from_base_epoch": multiple,
    }


def steps_multiple_error(steps: int, epoch_counts: dict[str, int]) -> Optional[str]:
    """The message for a ``--steps`` the rows cannot split into equal epochs, or None when all can.

    Args:
        steps: the budget.
        epoch_counts: each row's name -> its number of epochs.
    """
    unsplittable = {name: count for name, count in epoch_counts.items() if steps % count}
    if not unsplittable:
        return None
    multiple = math.lcm(*epoch_counts.values())
    lower, upper = (steps // multiple) * multiple, (steps // multiple + 1) * multiple
    nearest = f"{lower} or {upper}" if lower else f"{upper}"
    rows = ", ".join(f"{name} ({count} epochs)" for name, count in unsplittable.items())
    return (f"--steps {steps}: every row splits its steps into epochs of equal length, and {rows} cannot; "
            f"give a multiple of {multiple}, e.g. {nearest}")


def row_values(row: Row, base: dict, budget: Budget, steps_per_pass_of: Callable[[dict], int]) -> dict:
    """The whole configuration (nested dicts) of ``row`` on ``base`` with ``budget``.

    Args:
        row: the row.
        base: the base configuration, ``data.root`` set.
        budget: the steps or minutes of every run.
        steps_per_pass_of: a configuration -> the steps of one pass over its training snippets.

    Raises:
        ValueError: the row does not fit the base (its message names the row), or ``budget.steps``
            does not split into the row's epochs.
    """
    values = merge(base, row.overlay(base))
    try:
        config_from_dict(values)
    except ValueError as error:
        raise ValueError(f"row {row.name}: {error}") from error
    passes = steps_per_pass_of(values)
    if budget.steps is not None:
        fitted = fit_steps(values["schedule"], values["optim"], budget.steps, passes)
        values = merge(values, {"schedule": fitted["schedule"], "optim": fitted["optim"]})
        base_epoch_steps = budget.steps // sum(base["schedule"]["epochs_per_phase"])
    else:
        values = merge(values, {"schedule": {"max_minutes": float(budget.minutes)}})
        limit = base["schedule"]["max_steps_per_epoch"]
        base_epoch_steps = min(passes, limit) if limit else passes
    if row.one_phase_auto_mask:
        start = auto_mask_start_epoch(base["schedule"], base["objective"])
        schedule = values["schedule"]
        if start is None:
            schedule["auto_mask_phases"] = []
        else:
            warmup = max(int(base["schedule"]["auto_mask_warmup_steps"]), start * base_epoch_steps)
            schedule["auto_mask_warmup_steps"] = warmup
    return values


def describe_schedule(values: dict) -> str:
    """``"9 epochs of 80 steps (phases 1, 2, 3: 5, 1, 3 epochs), auto-mask from step 400"``."""
    schedule = values["schedule"]
    epochs = sum(schedule["epochs_per_phase"])
    steps = schedule["max_steps_per_epoch"]
    length = f"of {steps} step{'s' if steps > 1 else ''}" if steps else "of a whole pass each"
    phases = ", ".join(str(phase) for phase in schedule["phases"])
    counts = ", ".join(str(count) for count in schedule["epochs_per_phase"])
    text = f"{epochs} epochs {length} (phase{'s' if len(schedule['phases']) > 1 else ''} {phases}: {counts} epochs)"
    if schedule.get("max_minutes"):
        text += f", at most {schedule['max_minutes']:g} min"
    masked = [phase for phase in schedule["phases"] if phase in schedule["auto_mask_phases"]]
    if values["objective"]["auto_mask"] and masked:
        text += f", auto-mask in phase{'s' if len(masked) > 1 else ''} {', '.join(map(str, masked))}"
        if schedule["auto_mask_warmup_steps"]:
            text += f" from step {schedule['auto_mask_warmup_steps'] + 1}"
    else:
        text += ", no auto-mask"
    return text
