"""Training and validation snippets, with augmentation and sample order that resume exactly.

The order of an epoch and the augmentation of each sample are functions of ``(seed, epoch,
index)`` only, not of any global RNG or of the DataLoader's worker processes, so a run resumed
from a checkpoint (which stores the epoch and the position in it) sees exactly the batches an
uninterrupted run would see, with any number of workers and processes.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Iterable, Iterator, Optional

import torch
from torch.utils.data import Dataset, Sampler

from ..data import KittiOdometryDataset, SnippetAugmentation
from .config import DataConfig

#: Sample keys the training step reads (the rest of a sample, e.g. ground truth, stays behind).
TRAINING_KEYS = ("image_prev", "image", "image_next", "image_prev_aug", "image_aug", "image_next_aug", "K")


def _mix(*values: int) -> int:
    """A 63-bit seed from integers (SplitMix64 steps): nearby inputs give unrelated seeds."""
    state = 0x9E3779B97F4A7C15
    for value in values:
        state = (state ^ (int(value) & 0xFFFFFFFFFFFFFFFF)) * 0xBF58476D1CE4E5B9 & 0xFFFFFFFFFFFFFFFF
        state = (state ^ (state >> 31)) * 0x94D049BB133111EB & 0xFFFFFFFFFFFFFFFF
    return state >> 1


class EpochIndexedSnippets(Dataset):
    """A snippet dataset whose index is ``epoch * len + i``; sample ``i`` is augmented with a
    generator seeded from ``(seed, epoch, i)``.

    Args:
        dataset: a :class:`~asanet.data.snippets.SnippetDataset` built without augmentation.
        augmentation: a :class:`SnippetAugmentation`, or None.
        seed: the run's seed.
        keys: sample keys to keep (None keeps all).
    """

    def __init__(
        self,
        dataset: Dataset,
        augmentation: Optional[SnippetAugmentation],
        seed: int,
        keys: Optional[tuple] = TRAINING_KEYS,
    ) -> None:
        self.dataset, self.augmentation, self.seed, self.keys = dataset, augmentation, int(seed), keys

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, encoded: int) -> dict:
        epoch, index = divmod(int(encoded), len(self.dataset))
        sample = self.dataset[index]
        if self.augmentation is not None:
            generator = torch.Generator().manual_seed(_mix(self.seed, epoch, index))
            sample = self.augmentation(sample, generator)
        if self.keys is not None:
            sample = {key: sample[key] for key in self.keys if key in sample}
        return sample


class ResumableSampler(Sampler):
    """Shuffled order per epoch from ``(seed, epoch)``, sharded over processes, resumable.

    Like :class:`torch.utils.data.DistributedSampler` (process ``rank`` of ``world_size`` takes
    every ``world_size``-th index of the epoch's permutation; the last batch may be partial and no
    index is repeated), plus a ``start`` position: the first ``start`` indices of this process's
    share are skipped, which is how a resumed run continues mid-epoch. Yields
    ``epoch * len + i`` for :class:`EpochIndexedSnippets`.
    """

    def __init__(self, length: int, seed: int, rank: int = 0, world_size: int = 1, shuffle: bool = True) -> None:
        if length < 1:
            raise ValueError(f"a sampler needs at least one sample, got length {length}")
        self.length, self.seed, self.rank, self.world_size, self.shuffle = length, int(seed), rank, world_size, shuffle
        self.epoch, self.start = 0, 0

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        """Selects the epoch's order and skips the first ``start`` samples of this process's share."""
        self.epoch, self.start = int(epoch), int(start)

    def share(self) -> list[int]:
        if self.shuffle:
            generator = torch.Generator().manual_seed(_mix(self.seed, self.epoch, 0x5A3))
            order = torch.randperm(self.length, generator=generator).tolist()
        else:
            order = list(range(self.length))
        return order[self.rank :: self.world_size]

    def __iter__(self) -> Iterator[int]:
        offset = self.epoch * self.length
        for index in self.share()[self.start :]:
            yield offset + index

    def __len__(self) -> int:
        return max(0, math.ceil((self.length - self.rank) / self.world_size) - self.start)

    def state_dict(self) -> dict:
        return {"epoch": self.epoch, "start": self.start}


def held_out_split(data: DataConfig) -> tuple[list[str], list[str]]:
    """The training and validation sequence names of a data folder (see :class:`DataConfig`)."""
    root = Path(data.root)
    folder = root / "sequences"
    if not folder.is_dir():
        raise FileNotFoundError(
            f"no 'sequences' folder in {root} (KITTI odometry layout expected; `asanet synth --out DIR` writes one)"
        )
    available = sorted(p.name for p in folder.iterdir() if p.is_dir())
    if not available:
        raise ValueError(f"no sequences in {folder}")
    validation = list(data.val_sequences) or (available[-1:] if len(available) > 1 else [])
    training = list(data.train_sequences) or [name for name in available if name not in validation]
    for name in training + validation:
        if name not in available:
            raise ValueError(f"sequence {name!r} not found in {folder} (found {', '.join(available)})")
    overlap = sorted(set(training) & set(validation))
    if overlap:
        raise ValueError(f"sequences {overlap} are both trained on and held out")
    if not training:
        raise ValueError(f"no training sequences left in {folder} after holding out {validation}")
    return training, validation


def build_datasets(data: DataConfig, seed: int) -> tuple[EpochIndexedSnippets, Optional[KittiOdometryDataset]]:
    """The training snippets (augmented per :class:`DataConfig`) and the held-out ones (or None)."""
    training, validation = held_out_split(data)
    size = tuple(data.size)
    train_set = KittiOdometryDataset(data.root, training, size=size, stride=data.stride)
    augmentation = SnippetAugmentation() if data.augment else None
    val_set = KittiOdometryDataset(data.root, validation, size=size, stride=data.stride) if validation else None
    return EpochIndexedSnippets(train_set, augmentation, seed), val_set


def evenly_spaced(count: int, limit: int) -> list[int]:
    """``limit`` indices spread over ``range(count)`` (all of them when ``limit`` is 0 or larger)."""
    if limit <= 0 or limit >= count:
        return list(range(count))
    return [round(i * (count - 1) / (limit - 1)) for i in range(limit)] if limit > 1 else [count // 2]


def _worker_error(error: BaseException) -> Optional[str]:
    """The one-line message a sample raised in a DataLoader worker, or None for other errors.

    torch re-raises it in the main process with the worker's traceback pasted into the message
    (``Caught ValueError in DataLoader worker process 0.\nOriginal Traceback ...\nValueError: ...``).
    """
    text = str(error)
    if "\nOriginal Traceback" not in text:
        return None
    last = [line for line in text.splitlines() if line.strip()][-1]
    return last.partition(": ")[2] or last


def loaded_batches(loader: Iterable, where: Callable[[], str]) -> Iterator:
    """The batches of a DataLoader, with its failures as the one-line errors the command prints.

    An error a sample raised in a worker process is raised again as itself (e.g. the ValueError
    naming a damaged image), without the worker's traceback; a worker process that died (killed,
    out of memory) becomes a ``ChildProcessError`` starting with ``where()`` (the step).
    """
    iterator = iter(loader)
    while True:
        try:
            batch = next(iterator)
        except StopIteration:
            return
        except Exception as error:
            original = _worker_error(error)
            if original is not None:
                try:
                    replacement = type(error)(original)
                except Exception:
                    raise error from None
                raise replacement from error
            if isinstance(error, RuntimeError) and "DataLoader worker (pid" in str(error):
                first_line = str(error).splitlines()[0]
                raise ChildProcessError(f"{where()}: a data-loading worker process died ({first_line})") from error
            raise
        yield batch
