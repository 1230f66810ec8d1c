"""Training: configuration, the three phases, checkpoints and the loop (docs/training.md).

- :mod:`~asanet.train.config`: one dataclass per concern, YAML/JSON files, presets, overrides;
- :mod:`~asanet.train.system`: DepthNet and MotionNet (or the PoseNet baseline) per phase;
- :mod:`~asanet.train.data`: snippets whose order and augmentation resume exactly;
- :mod:`~asanet.train.trainer`: the loop, validation, logs, checkpoints, DDP;
- :mod:`~asanet.train.checkpoint`: atomic, verified checkpoints and RNG states.
"""

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .config import TrainConfig, config_to_dict, load_config
from .system import DepthMotionSystem
from .trainer import Trainer, TrainingDiverged, train

__all__ = [
    "CheckpointError",
    "DepthMotionSystem",
    "TrainConfig",
    "Trainer",
    "TrainingDiverged",
    "config_to_dict",
    "load_config",
    "load_checkpoint",
    "save_checkpoint",
    "train",
]
