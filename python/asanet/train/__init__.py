"""Training: configuration, the three phases, checkpoints and the loop (docs/training.md).

- :mod:`~asanet.train.config`: one dataclass per concern, YAML/JSON files, presets, overrides;
- :mod:`~asanet.train.data`: snippets whose order and augmentation resume exactly;
- :mod:`~asanet.train.trainer`: the loop, logs, checkpoints, DDP;
- :mod:`~asanet.train.validation`: the held-out metrics of the current networks;
- :mod:`~asanet.train.checkpoint`: atomic, verified checkpoints and RNG states.

The networks of a step, per phase, are :class:`asanet.networks.DepthMotionSystem`.
"""

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .config import TrainConfig, config_to_dict, load_config
from .trainer import Trainer, TrainingDiverged, train

__all__ = [
    "CheckpointError",
    "TrainConfig",
    "Trainer",
    "TrainingDiverged",
    "config_to_dict",
    "load_config",
    "load_checkpoint",
    "save_checkpoint",
    "train",
]
