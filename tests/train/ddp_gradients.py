"""Gradients of one phase-2 batch of 4 snippets, in one process or split over ``torchrun`` ranks.

    python ddp_gradients.py DATA OUT RESULT.pt                         # one process, whole batch
    python -m torch.distributed.run --nproc_per_node 2 ddp_gradients.py DATA OUT RESULT.pt

Phase 2 trains only the motion-field decoder, which has no BatchNorm, while the frozen parts
keep their statistics (eval mode): the averaged gradient of two halves must then equal the
gradient of the whole batch (with BatchNorm in training mode each process would normalise over
its own half, as plain DDP does). Computed in float64.
"""

import sys

import torch
from torch.utils.data import default_collate

from asanet.train.config import load_config
from asanet.train.trainer import Trainer


def main(data: str, out: str, result: str) -> None:
    torch.set_num_threads(1)
    config = load_config(
        None,
        {
            "data": {"root": data, "size": [64, 64], "augment": False},
            "optim": {"batch_size": 4},
            "schedule": {"phases": [2], "epochs_per_phase": [1]},
            "logging": {"out": out, "progress": False, "validate": False},
        },
    )
    trainer = Trainer(config, overwrite=True)
    share = 4 // trainer.world_size
    indices = range(trainer.rank * share, (trainer.rank + 1) * share)
    # float64, so that the comparison is not blurred by float32 rounding of different batch sizes
    batch = {key: value.double() for key, value in default_collate([trainer.train_set[i] for i in indices]).items()}
    trainer.system.double()
    trainer.compute_gradients(trainer.model_for(2), batch, 2)
    if trainer.rank == 0:
        gradients = {
            name: p.grad.detach().clone() for name, p in trainer.system.named_parameters() if p.grad is not None
        }
        torch.save(gradients, result)
    if torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()


if __name__ == "__main__":
    main(*sys.argv[1:4])
