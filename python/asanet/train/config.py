"""Training configuration: one dataclass per concern, read from YAML/JSON, overridable.

:class:`TrainConfig` gathers :class:`DataConfig`, :class:`ModelConfig`,
:class:`~asanet.losses.ObjectiveConfig`, :class:`OptimConfig`, :class:`ScheduleConfig` and
:class:`LoggingConfig`. :func:`load_config` reads a file (``.yaml``/``.yml``/``.json``) or a
preset name (:data:`PRESETS`: ``"paper"``, the paper's KITTI set-up; ``"kitti-eigen-zhou"`` and
``"kitti-odometry"``, its depth and odometry protocols; ``"small"``, the CPU configuration that
learns on synthetic data in minutes); :func:`apply_overrides` applies
``section.field=value`` strings (values parsed as YAML); :func:`config_to_dict` gives the
resolved configuration that each run saves.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Union

from .._validation import read_text
from ..losses import PHASES, ObjectiveConfig
from ..networks.motion import FIELD_KINDS

#: The values of :attr:`DataConfig.dataset` (besides ``"auto"``).
DATASETS = ("kitti_odometry", "kitti_raw", "videos")
#: Split-file sides and the KITTI cameras they stand for (``l`` = ``image_02``, ``r`` = ``image_03``).
SIDES = ("l", "r")


@dataclass
class DataConfig:
    """Where the snippets come from (docs/training.md, data).

    Attributes:
        root: the data: a folder in the KITTI odometry layout (``sequences/NN/image_2``,
            ``calib.txt``, ``poses/NN.txt``; what ``asanet synth`` writes), a KITTI raw folder
            (Monodepth2's layout), or a folder of videos / frame folders (or one video).
        dataset: ``"kitti_odometry"``, ``"kitti_raw"``, ``"videos"``, or ``"auto"``: recognised
            from ``root`` (``sequences/``: odometry; ``<date>/calib_cam_to_cam.txt``: raw; else
            videos). ``asanet train`` saves the recognised name.
        train_split: a split file in Monodepth2's format: KITTI raw lines
            ``<date>/<drive> <frame> l|r``, odometry lines ``<sequence> <frame> l|r``; each line
            is a target frame, its neighbours at ``frame ± stride``. Empty: KITTI raw derives an
            Eigen-Zhou split from the folder (:func:`asanet.data.splits.eigen_zhou_split`), the
            odometry layout takes ``train_sequences``.
        val_split: the held-out split file; empty = ``val_files.txt`` beside ``train_split``
            where it exists (Monodepth2's ``splits/<name>/`` folders).
        val_depth_file: ground-truth depth of the ``val_split`` lines exported by
            ``asanet export-gt-depth``; empty = the Velodyne scans where every line has one, else
            ``gt_depths.npz`` beside ``val_split``, else none (validation then reports
            ``depth_ground_truth: false`` and the pose metrics).
        train_sequences: odometry layout, or videos (by file name or stem): what to train on;
            empty = everything not held out.
        val_sequences: held out for validation; empty = the last one that ``train_sequences``
            does not name (with ``train_sequences`` empty: the last one, when there are at least
            two), none where every one is trained on.
        cameras: without split files, the cameras whose frames make snippets, ``"l"``
            (``image_2`` / ``image_02``) and/or ``"r"`` (``image_3`` / ``image_03``): of the
            odometry layout's sequences, and of KITTI raw's derived split.
        intrinsics: videos: the camera of the original frames, ``[fx, fy, cx, cy]`` in pixels, or
            an intrinsics file (one K, or one line ``NAME: fx fy cx cy`` per video).
        cache_dir: videos: where each video is decoded once (PNG frames at ``size``); empty =
            ``$XDG_CACHE_HOME/asanet/frames`` (``~/.cache/asanet/frames``).
        size: network input ``[width, height]``, multiples of 32, at least 64.
        stride: frames between ``I_t`` and its neighbours (Monodepth2's ``frame_ids [0, -1, 1]``
            is stride 1).
        augment: Monodepth2's colour jitter and flip (docs/method.md, training).
        workers: DataLoader worker processes (0 = load in the training process).
        val_max_snippets: validate on at most this many evenly spaced held-out snippets (0 = all).
    """

    root: str = ""
    dataset: str = "auto"
    train_split: str = ""
    val_split: str = ""
    val_depth_file: str = ""
    train_sequences: list = field(default_factory=list)
    val_sequences: list = field(default_factory=list)
    cameras: list = field(default_factory=lambda: ["l"])
    intrinsics: Any = ""
    cache_dir: str = ""
    size: list = field(default_factory=lambda: [640, 192])
    stride: int = 1
    augment: bool = True
    workers: int = 0
    val_max_snippets: int = 0


@dataclass
class ModelConfig:
    """The networks.

    Attributes:
        num_layers: ResNet depth of every encoder, 18 or 50.
        pose_network: ``"asanet"`` (MotionNet: ASANet encoder, ego-motion and motion-field
            decoders) or ``"resnet"`` (Monodepth2's plain PoseNet: the baseline, phase 1 only).
        pretrained: a local torchvision ResNet checkpoint for the encoders' ImageNet weights, or
            empty for random initialisation. Nothing is downloaded.
        pair_order: how a pair enters MotionNet. ``"temporal"`` stacks the earlier frame first,
            ``(I_{t-1}, I_t)`` and ``(I_t, I_{t+1})``, and inverts the first prediction, so both
            pairs are forward motions (Monodepth2); ``"target_first"`` stacks ``(I_t, I_s)``.
            Either way the field used for a pair lives on that pair's target pixels: the
            motion-field decoder has one output per role of a pair (first or second frame as the
            target), and the system takes the pair's role (docs/method.md, networks).
        motion_field: what the motion field's per-pixel residual holds: ``"se3"`` (the paper, a
            6-DoF ``ΔT``) or ``"translation"`` (a residual translation only, Li et al. 2020).
        motion_field_translation_scale: metres per unit of the motion-field decoder's raw
            translation output (0.01, the ego-motion decoder's scale, by default).
        channels_last: run the networks in channels-last memory format (faster on CPUs).
        precision: ``"float32"``, ``"bfloat16"``: mixed precision, the networks' forward and
            backward under ``torch.autocast(bfloat16)`` while the weights, Adam's state and the
            objective stay float32 (faster only on CPUs with AMX or AVX-512 BF16, which compute
            bfloat16 convolutions natively: docs/performance.md, training step), or ``"auto"``
            (the ``small`` preset): ``"bfloat16"`` where the
            training device computes it natively, else ``"float32"``
            (:func:`asanet.networks.system.resolve_precision`; the run saves the resolved value).
            Training only: evaluation and inference run in float32. Its learning curve:
            docs/training.md.
    """

    num_layers: int = 18
    pose_network: str = "asanet"
    pretrained: str = ""
    pair_order: str = "temporal"
    motion_field: str = "se3"
    motion_field_translation_scale: float = 0.01
    channels_last: bool = True
    precision: str = "float32"


#: The values of :attr:`ModelConfig.precision`.
PRECISIONS = ("float32", "bfloat16", "auto")


@dataclass
class OptimConfig:
    """Adam and its learning-rate schedule.

    Attributes:
        learning_rate: initial learning rate.
        betas: Adam's ``(β1, β2)``.
        batch_size: snippets per step over all processes (each of ``N`` processes takes
            ``batch_size / N``); a last partial batch is used, not dropped.
        lr_decay_epochs: the last this many epochs of the run train at
            ``learning_rate * lr_decay_factor`` (paper: the last 5 epochs of phase 3).
        lr_decay_factor: the factor of that drop.
        grad_clip_norm: clip the global gradient norm to this value (0 = off).
        ego_motion_lr_factor: the ego-motion decoder learns at ``learning_rate`` times this (its
            output is scaled by 0.01, so an untrained network predicts translations of about
            1e-3 per frame); a larger factor learns no faster on the synthetic data
            (docs/training.md).
        motion_field_lr_factor: the motion-field decoder learns at ``learning_rate`` times this
            (it starts from a zero output and, in a short schedule, has only phase 2 to learn
            each moving object's motion).
    """

    learning_rate: float = 1e-4
    betas: list = field(default_factory=lambda: [0.9, 0.999])
    batch_size: int = 4
    lr_decay_epochs: int = 5
    lr_decay_factor: float = 0.1
    grad_clip_norm: float = 0.0
    ego_motion_lr_factor: float = 1.0
    motion_field_lr_factor: float = 1.0


@dataclass
class ScheduleConfig:
    """The phases and how long each runs.

    Attributes:
        phases: the phases to run, in order, a subsequence of ``[1, 2, 3]``.
        epochs_per_phase: epochs of each listed phase (one number per phase).
        max_steps_per_epoch: cut each epoch after this many steps (0 = a whole pass).
        auto_mask_warmup_steps: the first this many steps of the run train without the auto-mask:
            untrained networks warp almost by the identity, which the auto-mask would discard.
        auto_mask_phases: the phases whose steps apply the auto-mask (when ``objective.auto_mask``
            is on and the warm-up is over); the paper's: all.
        max_minutes: wall-time budget of the whole run (0 = none), split over the epochs in
            proportion; the run ends with a validation and a checkpoint.
    """

    phases: list = field(default_factory=lambda: [1, 2, 3])
    epochs_per_phase: list = field(default_factory=lambda: [10, 10, 10])
    max_steps_per_epoch: int = 0
    auto_mask_warmup_steps: int = 0
    auto_mask_phases: list = field(default_factory=lambda: [1, 2, 3])
    max_minutes: float = 0.0


@dataclass
class LoggingConfig:
    """Logs, checkpoints, validation.

    Attributes:
        out: run folder (configuration, ``log.jsonl``, ``metrics.json``, ``checkpoints/``).
        log_every: write a log line every this many steps.
        checkpoint_every: write a checkpoint every this many steps (0 = at epoch ends only).
        validate: validate before the first step and at each epoch end.
        progress: show a progress bar (rank 0).
    """

    out: str = "runs/train"
    log_every: int = 10
    checkpoint_every: int = 200
    validate: bool = True
    progress: bool = True


@dataclass
class TrainConfig:
    """The whole configuration of a training run (see the section classes)."""

    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    seed: int = 0
    device: str = "cpu"

    def __post_init__(self) -> None:
        validate_config(self)


_SECTIONS = {
    "data": DataConfig,
    "model": ModelConfig,
    "objective": ObjectiveConfig,
    "optim": OptimConfig,
    "schedule": ScheduleConfig,
    "logging": LoggingConfig,
}


def _small_preset() -> dict:
    """The CPU configuration of the learning benchmark and the demo (160x64 synthetic data).

    Each choice measured on the demo's data against the one before (docs/training.md): the
    auto-mask from phase 2 on only (from the first step it throws away the near-identity warps
    of the untrained networks and nothing is learned), sparing the ego-motion (with the pixels it
    drops dropped for the ego-motion too, the rotation drifts: t_err 6 % -> 39 %); all of phase 3
    at the decayed learning rate (at 2e-4 the depth got worse in phase 3); ten times the paper's
    disparity smoothness; mixed precision where the CPU computes bfloat16 natively (the same
    learning in about two thirds of the time).
    """
    return {
        "data": {"size": [160, 64], "val_max_snippets": 24, "workers": 0},
        "model": {"precision": "auto"},
        "optim": {"learning_rate": 2e-4, "lr_decay_epochs": 3},
        "objective": {"auto_mask": True, "auto_mask_ego_motion": False, "disparity_smoothness_weight": 1e-2},
        "schedule": {"phases": [1, 2, 3], "epochs_per_phase": [5, 1, 3], "auto_mask_phases": [2, 3]},
        "logging": {"log_every": 10, "checkpoint_every": 0},
    }


def _kitti_eigen_zhou_preset() -> dict:
    """The paper's depth set-up (Table 1): KITTI raw, Eigen-Zhou training split, 640x192, batch 4,
    the three phases of 10 epochs, lr 1e-4 and 1e-5 for the last 5 epochs (the defaults).

    With no ``data.train_split`` the split is derived from the KITTI folder
    (:func:`asanet.data.splits.eigen_zhou_split`); Monodepth2's ``splits/eigen_zhou`` files give
    the paper's exact 39,810 training and 4,424 validation snippets.
    """
    return {"data": {"dataset": "kitti_raw", "cameras": list(SIDES)}}


def _kitti_odometry_preset() -> dict:
    """The paper's visual-odometry set-up (Table 2): KITTI odometry sequences 00-08, both colour
    cameras (the paper's 36,671 + 4,075 snippets are those frames), phase 1 only, held-out 09
    and 10 (validated on their poses; the odometry layout has no depth).

    Phase 1 runs 20 epochs, the learning rate dropping to 1e-5 for the last 5: the 20 epochs that
    the paper gives each network and its drop after 15 (its VO training is "the first phase"
    of that schedule, without the epoch count; 20 is this project's reading).
    """
    return {
        "data": {
            "dataset": "kitti_odometry",
            "train_sequences": [f"{n:02d}" for n in range(9)],
            "val_sequences": ["09", "10"],
            "cameras": list(SIDES),
        },
        "schedule": {"phases": [1], "epochs_per_phase": [20]},
    }


#: Named configurations: ``paper`` is the paper's KITTI set-up (the dataclass defaults);
#: ``kitti-eigen-zhou`` and ``kitti-odometry`` its two protocols (docs/training.md, data).
PRESETS = {
    "paper": dict,
    "small": _small_preset,
    "kitti-eigen-zhou": _kitti_eigen_zhou_preset,
    "kitti-odometry": _kitti_odometry_preset,
}


def validate_config(config: TrainConfig) -> None:
    """Raises ``ValueError`` naming the first field that is out of range (sections in order)."""
    _validate_data(config.data)
    _validate_model(config.model)
    _validate_optim(config.optim)
    _validate_schedule(config.schedule, config.model)
    logging = config.logging
    _check_int("logging.log_every", logging.log_every, 1)
    _check_int("logging.checkpoint_every", logging.checkpoint_every, 0)
    _check_int("seed", config.seed, 0)
    if not isinstance(config.device, str) or not (config.device == "cpu" or config.device.startswith("cuda")):
        raise ValueError(f"device must be 'cpu' or 'cuda[:N]', got {config.device!r}")


def _validate_model(model: ModelConfig) -> None:
    if model.num_layers not in (18, 50):
        raise ValueError(f"model.num_layers must be 18 or 50, got {model.num_layers!r}")
    if model.pose_network not in ("asanet", "resnet"):
        raise ValueError(f"model.pose_network must be 'asanet' or 'resnet', got {model.pose_network!r}")
    if model.pair_order not in ("temporal", "target_first"):
        raise ValueError(f"model.pair_order must be 'temporal' or 'target_first', got {model.pair_order!r}")
    scale = model.motion_field_translation_scale
    if isinstance(scale, bool) or not (isinstance(scale, (int, float)) and scale > 0):
        raise ValueError(f"model.motion_field_translation_scale must be a positive number, got {scale!r}")
    if model.motion_field not in FIELD_KINDS:
        raise ValueError(f"model.motion_field must be one of {FIELD_KINDS}, got {model.motion_field!r}")
    if model.precision not in PRECISIONS:
        raise ValueError(f"model.precision must be one of {PRECISIONS}, got {model.precision!r}")


def _validate_optim(optim: OptimConfig) -> None:
    if not isinstance(optim.learning_rate, (int, float)) or not optim.learning_rate > 0:
        raise ValueError(f"optim.learning_rate must be a positive number, got {optim.learning_rate!r}")
    if len(optim.betas) != 2 or not all(isinstance(b, (int, float)) and 0 <= b < 1 for b in optim.betas):
        raise ValueError(f"optim.betas must be two numbers in [0, 1), got {optim.betas!r}")
    _check_int("optim.batch_size", optim.batch_size, 1)
    _check_int("optim.lr_decay_epochs", optim.lr_decay_epochs, 0)
    if not isinstance(optim.lr_decay_factor, (int, float)) or not 0 < optim.lr_decay_factor <= 1:
        raise ValueError(f"optim.lr_decay_factor must be in (0, 1], got {optim.lr_decay_factor!r}")
    for name in ("ego_motion_lr_factor", "motion_field_lr_factor"):
        factor = getattr(optim, name)
        if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not factor > 0:
            raise ValueError(f"optim.{name} must be a positive number, got {factor!r}")
    if not isinstance(optim.grad_clip_norm, (int, float)) or optim.grad_clip_norm < 0:
        raise ValueError(f"optim.grad_clip_norm must be >= 0, got {optim.grad_clip_norm!r}")


def _validate_schedule(schedule: ScheduleConfig, model: ModelConfig) -> None:
    """``schedule``'s fields; the baseline (``model.pose_network == "resnet"``) trains phase 1 only."""
    phases = schedule.phases
    if not phases or any(p not in PHASES for p in phases) or list(phases) != sorted(set(phases)):
        raise ValueError(f"schedule.phases must be an increasing subsequence of [1, 2, 3], got {phases!r}")
    if model.pose_network == "resnet" and list(phases) != [1]:
        raise ValueError(
            f"model.pose_network 'resnet' (the baseline) has no motion field: schedule.phases must be [1], "
            f"got {phases!r}"
        )
    if len(schedule.epochs_per_phase) != len(phases):
        raise ValueError(
            f"schedule.epochs_per_phase must give one epoch count per phase {phases}, got {schedule.epochs_per_phase!r}"
        )
    for epochs in schedule.epochs_per_phase:
        _check_int("schedule.epochs_per_phase", epochs, 1)
    _check_int("schedule.max_steps_per_epoch", schedule.max_steps_per_epoch, 0)
    _check_int("schedule.auto_mask_warmup_steps", schedule.auto_mask_warmup_steps, 0)
    masked = schedule.auto_mask_phases
    if not isinstance(masked, (list, tuple)) or any(isinstance(p, bool) or p not in PHASES for p in masked):
        raise ValueError(f"schedule.auto_mask_phases must be a list of phases out of [1, 2, 3], got {masked!r}")
    if not isinstance(schedule.max_minutes, (int, float)) or schedule.max_minutes < 0:
        raise ValueError(f"schedule.max_minutes must be >= 0, got {schedule.max_minutes!r}")


def _validate_data(data: DataConfig) -> None:
    """Raises ``ValueError`` naming the first ``data`` field out of range (and normalises names)."""
    if len(data.size) != 2 or any(isinstance(v, bool) or not isinstance(v, int) or v < 64 or v % 32 for v in data.size):
        raise ValueError(
            f"data.size must be [width, height], multiples of 32 and at least 64 (the networks' 1/32 scale "
            f"needs 2 pixels), got {data.size!r}"
        )
    _check_int("data.stride", data.stride, 1)
    _check_int("data.workers", data.workers, 0)
    _check_int("data.val_max_snippets", data.val_max_snippets, 0)
    if data.dataset not in DATASETS + ("auto",):
        raise ValueError(f"data.dataset must be one of {DATASETS + ('auto',)}, got {data.dataset!r}")
    for name in ("root", "train_split", "val_split", "val_depth_file", "cache_dir"):
        if not isinstance(getattr(data, name), str):
            raise ValueError(f"data.{name} must be a path (a string, empty for none), got {getattr(data, name)!r}")
    for name in ("train_sequences", "val_sequences"):
        value = getattr(data, name)
        if not isinstance(value, list):
            raise ValueError(f"data.{name} must be a list of sequence names, got {value!r}")
        setattr(data, name, [f"{item:02d}" if isinstance(item, int) else str(item) for item in value])
    cameras = data.cameras
    if not isinstance(cameras, list) or not cameras or any(c not in SIDES for c in cameras) or len(set(cameras)) < len(
        cameras
    ):
        raise ValueError(f"data.cameras must be a list out of {list(SIDES)} without repeats, got {cameras!r}")
    intrinsics = data.intrinsics
    numbers = isinstance(intrinsics, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in intrinsics
    )
    if not (isinstance(intrinsics, str) or (numbers and len(intrinsics) in (4, 9))):
        raise ValueError(
            f"data.intrinsics must be [fx, fy, cx, cy] (pixels), a 3x3 K as 9 numbers, or an intrinsics file, "
            f"got {intrinsics!r}"
        )


def _check_int(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")


def config_to_dict(config: TrainConfig) -> dict:
    """The configuration as plain JSON-compatible data (lists, numbers, strings)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def identity_of(config_dict: dict) -> dict:
    """The part of a configuration that a resumed run must share with its checkpoint.

    A key an older checkpoint's configuration lacks is left out of its identity, so the
    comparison names it as a difference instead of failing on it.
    """
    data, schedule = config_dict["data"], config_dict["schedule"]
    data_keys = ("dataset", "train_split", "val_split", "train_sequences", "val_sequences", "cameras", "intrinsics",
                 "size", "stride", "augment")
    schedule_keys = ("phases", "epochs_per_phase", "max_steps_per_epoch", "auto_mask_warmup_steps", "auto_mask_phases")
    return {
        "model": config_dict["model"],
        "objective": config_dict["objective"],
        "optim": config_dict["optim"],
        "seed": config_dict["seed"],
        "data": {key: data[key] for key in data_keys if key in data},
        "schedule": {key: schedule[key] for key in schedule_keys if key in schedule},
    }


def _numbers_from_strings(cls, values: dict) -> dict:
    """Reads strings such as ``"1e-4"`` as numbers for the float fields of ``cls``: YAML 1.1 (PyYAML)
    reads an exponent without a dot as a string, where the user means the number."""
    floats = {
        f.name for f in dataclasses.fields(cls) if isinstance(f.default, float) and not isinstance(f.default, bool)
    }
    result = dict(values)
    for name in floats & set(values):
        if isinstance(values[name], str):
            try:
                result[name] = float(values[name])
            except ValueError:
                pass  # left for the range checks to report
    return result


def config_from_dict(values: dict) -> TrainConfig:
    """Builds a :class:`TrainConfig` from nested dicts; unknown keys raise ``ValueError`` naming them."""
    if not isinstance(values, dict):
        raise ValueError(f"a configuration must be a mapping of sections, got {type(values).__name__}")
    sections: dict[str, Any] = {}
    for key, value in values.items():
        if key in _SECTIONS:
            cls = _SECTIONS[key]
            if not isinstance(value, dict):
                raise ValueError(f"configuration section {key!r} must be a mapping, got {value!r}")
            known = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(value) - known)
            if unknown:
                raise ValueError(
                    f"unknown field(s) {', '.join(f'{key}.{name}' for name in unknown)}; "
                    f"{key} has {', '.join(sorted(known))}"
                )
            try:
                sections[key] = cls(**_numbers_from_strings(cls, value))
            except TypeError as error:  # a wrongly typed value reaching a dataclass check
                raise ValueError(f"configuration section {key!r}: {error}") from error
        elif key in ("seed", "device"):
            sections[key] = value
        else:
            raise ValueError(
                f"unknown configuration section {key!r}; sections are {', '.join(list(_SECTIONS) + ['seed', 'device'])}"
            )
    return TrainConfig(**sections)


def _merge(base: dict, update: dict) -> dict:
    merged = dict(base)
    for key, value in update.items():
        merged[key] = (
            _merge(merged[key], value) if isinstance(value, dict) and isinstance(merged.get(key), dict) else value
        )
    return merged


def load_config(source: Optional[Union[str, Path]] = None, overrides: Optional[dict] = None) -> TrainConfig:
    """Reads a configuration: a preset name, a ``.yaml``/``.yml``/``.json`` file, or None (paper).

    Values not given keep the defaults of the dataclasses (a file may hold only what it
    changes). ``overrides`` (nested dicts) are applied last.
    """
    values: dict = {}
    if source is not None and str(source) in PRESETS:
        values = PRESETS[str(source)]()
    elif source is not None:
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"configuration file not found: {path} (or a preset: {', '.join(PRESETS)})")
        text = read_text(path, "configuration file")
        try:
            if path.suffix.lower() == ".json":
                values = json.loads(text)
            else:
                import yaml

                values = yaml.safe_load(text) or {}
        except Exception as error:  # yaml.YAMLError / json.JSONDecodeError
            raise ValueError(f"{path}: not a readable configuration: {_one_line(error)}") from error
    if overrides:
        values = _merge(values, overrides)
    return config_from_dict(values)


def _one_line(error: Exception) -> str:
    """A parser's error in one line: YAML's own message spans several (the line, a caret)."""
    mark, problem = getattr(error, "problem_mark", None), getattr(error, "problem", None)
    if mark is not None and problem:
        return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
    return " ".join(str(error).split())


def parse_override(text: str) -> dict:
    """``"optim.learning_rate=3e-4"`` -> ``{"optim": {"learning_rate": 0.0003}}`` (value read as YAML)."""
    key, separator, raw = text.partition("=")
    if not separator or not key.strip():
        raise ValueError(f"an override must look like section.field=value, got {text!r}")
    import yaml

    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as error:
        raise ValueError(f"override {text!r}: value is not readable: {_one_line(error)}") from error
    if isinstance(value, str):  # YAML 1.1 reads 1e-4 (no dot) as a string; a user means the number
        try:
            value = float(value) if any(c in value.lower() for c in ".e") else int(value)
        except ValueError:
            pass
    result: dict = {}
    cursor = result
    parts = key.strip().split(".")
    for part in parts[:-1]:
        cursor = cursor.setdefault(part, {})
    cursor[parts[-1]] = value
    return result


def apply_overrides(base: dict, overrides: list[dict]) -> dict:
    """Merges each override dict into ``base`` in order."""
    for override in overrides:
        base = _merge(base, override)
    return base
