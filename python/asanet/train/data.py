"""Training and validation snippets, with augmentation and sample order that resume exactly.

The order of an epoch and the augmentation of each sample are functions of ``(seed, epoch,
index)`` only, not of any global RNG or of the DataLoader's worker processes, so a run resumed
from a checkpoint (which stores the epoch and the position in it) sees exactly the batches an
uninterrupted run would see, with any number of workers and processes.
"""

from __future__ import annotations

import functools
import math
import os
import sys
from pathlib import Path
from typing import Callable, Iterable, Iterator, Optional, Union

import torch
from torch.utils.data import Dataset, Sampler

from ..data.ground_truth import GROUND_TRUTH_NAME, ground_truth_for_split
from ..data.kitti_odometry import KittiOdometryDataset
from ..data.kitti_raw import SIDE_TO_CAMERA, KittiRawDataset, raw_velodyne_path, read_split, split_name
from ..data.snippets import SnippetDataset, existing_files
from ..data.splits import DerivedSplit, eigen_zhou_split, is_kitti_raw
from ..data.transforms import SnippetAugmentation
from ..data.video import VIDEO_EXTENSIONS, VideoFolderDataset, list_sources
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


def detect_dataset(root: Union[str, Path]) -> str:
    """The :data:`~asanet.train.config.DATASETS` name of a data folder: ``sequences/`` makes it
    ``kitti_odometry``, a ``<date>/calib_cam_to_cam.txt`` ``kitti_raw``, videos or folders of
    frames ``videos``.

    Raises:
        FileNotFoundError: ``root`` does not exist.
        ValueError: ``root`` is none of these (all three layouts named).
    """
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"data folder not found: {root}")
    if root.is_file():
        if root.suffix.lower() in VIDEO_EXTENSIONS:
            return "videos"
        raise ValueError(f"{root} is a file; --data takes a folder (KITTI odometry or raw, videos) or a video file")
    if (root / "sequences").is_dir():
        return "kitti_odometry"
    if is_kitti_raw(root):
        return "kitti_raw"
    try:
        list_sources(root)
    except ValueError:
        raise ValueError(
            f"no data recognised in {root}: not the KITTI odometry layout (no sequences/), not KITTI raw (no "
            "<date>/calib_cam_to_cam.txt), and no videos or folders of frames"
        ) from None
    return "videos"


def resolved_dataset(data: DataConfig) -> str:
    """``data.dataset``, or what :func:`detect_dataset` finds in ``data.root`` for ``"auto"``."""
    return detect_dataset(data.root) if data.dataset == "auto" else data.dataset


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
    return _train_and_held_out(available, data, f"found in {folder}")


def _train_and_held_out(available: list[str], data: DataConfig, where: str, matches=None) -> tuple[list, list]:
    """``data.train_sequences`` / ``val_sequences`` of ``available`` (default held out: the last
    one not trained on, none where all are; default trained on: everything not held out)."""
    matches = matches or str.__eq__  # (a name given, an available name)
    training = list(data.train_sequences)
    untrained = [name for name in available if not any(matches(given, name) for given in training)]
    validation = list(data.val_sequences) or (untrained[-1:] if training or len(available) > 1 else [])
    training = training or [name for name in available if not any(matches(held_out, name) for held_out in validation)]
    for name in training + validation:
        if not any(matches(name, item) for item in available):
            raise ValueError(f"sequence {name!r} not {where} (found {', '.join(available)})")
    overlap = sorted(set(training) & set(validation))
    if overlap:
        raise ValueError(f"sequences {overlap} are both trained on and held out")
    if not training:
        raise ValueError(f"no training sequences left ({where}) after holding out {validation}")
    return training, validation


def _sibling_val_split(train_split: str) -> str:
    """Monodepth2's ``splits/<name>/val_files.txt`` beside a ``train_split``, or ``""``."""
    if not train_split:
        return ""
    sibling = Path(train_split).parent / "val_files.txt"
    return str(sibling) if sibling.is_file() and sibling != Path(train_split) else ""


def odometry_datasets(data: DataConfig) -> tuple[SnippetDataset, Optional[SnippetDataset]]:
    """The odometry layout: split files, or sequences (of ``data.cameras``)."""
    size, stride = tuple(data.size), data.stride
    cameras = [SIDE_TO_CAMERA[side] for side in data.cameras]
    if data.train_split:
        train_set = KittiOdometryDataset(data.root, split=data.train_split, size=size, stride=stride)
        val_split = data.val_split or _sibling_val_split(data.train_split)
        if val_split:
            return train_set, KittiOdometryDataset(data.root, split=val_split, size=size, stride=stride)
        validation = list(data.val_sequences)
    else:
        training, validation = held_out_split(data)
        train_set = KittiOdometryDataset(data.root, training, camera=cameras, size=size, stride=stride)
    if not validation:
        return train_set, None
    return train_set, KittiOdometryDataset(data.root, validation, camera=cameras, size=size, stride=stride)


def _raw_validation_depth(data: DataConfig, split: Union[str, list]) -> tuple[Union[bool, str], Optional[list]]:
    """``(load_depth, depth_maps)`` of the KITTI raw validation split (``DataConfig.val_depth_file``):
    the exported file; else the Velodyne scans of the lines that have one (the others count as
    images without ground truth, ``images_skipped``); else ``gt_depths.npz`` beside the split."""
    entries, name = read_split(split, data.root), split_name(split)
    if data.val_depth_file:
        return True, ground_truth_for_split(data.val_depth_file, entries, name)
    scans = [raw_velodyne_path(data.root, entry.folder, entry.frame) for entry in entries]
    if existing_files(scans):
        return "available", None
    exported = Path(split).parent / GROUND_TRUTH_NAME if isinstance(split, str) else None
    if exported is not None and exported.is_file():
        return True, ground_truth_for_split(exported, entries, name)
    return False, None


@functools.lru_cache(maxsize=4)
def derived_raw_split(root: str, stride: int, sides: tuple) -> DerivedSplit:
    """:func:`~asanet.data.splits.eigen_zhou_split` of a folder, derived once per process."""
    return eigen_zhou_split(root, stride=stride, sides=sides)


def raw_splits(data: DataConfig) -> tuple[Union[str, list], Optional[Union[str, list]]]:
    """The training and validation splits of KITTI raw: files, or lines derived from the folder."""
    if data.train_split:
        return data.train_split, data.val_split or _sibling_val_split(data.train_split) or None
    if data.val_split:
        raise ValueError("data.val_split is set but data.train_split is not: give both, or neither (an "
                         "Eigen-Zhou split is then derived from the folder)")
    derived = derived_raw_split(str(data.root), data.stride, tuple(data.cameras))
    return derived.train, derived.val or None


def raw_datasets(data: DataConfig) -> tuple[SnippetDataset, Optional[SnippetDataset]]:
    """KITTI raw: the split files, or an Eigen-Zhou split derived from the folder."""
    size, stride = tuple(data.size), data.stride
    train_split, val_split = raw_splits(data)
    train_set = KittiRawDataset(data.root, train_split, size=size, stride=stride)
    if val_split is None:
        return train_set, None
    load_depth, depth_maps = _raw_validation_depth(data, val_split)
    val_set = KittiRawDataset(data.root, val_split, size=size, stride=stride, load_depth=load_depth,
                              depth_maps=depth_maps)
    return train_set, val_set


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/asanet/frames``, or ``~/.cache/asanet/frames``: where videos are decoded."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "asanet" / "frames"


def _decode_progress(name: str, done: int, total: int) -> None:
    """A one-line decoding progress on a terminal's stderr (nothing when stderr is not one)."""
    if sys.stderr.isatty():
        end = "\n" if done >= total else ""
        print(f"\rdecoding {name}: {done}/{total} frames", end=end, file=sys.stderr, flush=True)


def _names_a_source(name: str, source_name: str) -> bool:
    """Whether ``name`` (of ``data.train_sequences`` / ``val_sequences``) designates the source
    ``source_name``: its file name or stem."""
    return name in (source_name, Path(source_name).stem)


def video_split(data: DataConfig) -> tuple[list[str], list[str]]:
    """The training and held-out videos / frame folders of ``data.root`` (by name)."""
    names = [source.name for source in list_sources(data.root)]
    return _train_and_held_out(names, data, f"a video or frame folder in {data.root}", matches=_names_a_source)


def video_datasets(data: DataConfig) -> tuple[SnippetDataset, Optional[SnippetDataset]]:
    """Videos and frame folders: the last one held out (``data.val_sequences`` / ``train_sequences``)."""
    if data.intrinsics in ("", []):
        raise ValueError(
            f"{data.root}: videos need the camera's intrinsics: --intrinsics FILE or --fx --fy --cx --cy "
            "(data.intrinsics), of the original frames in pixels"
        )
    training, validation = video_split(data)
    cache = data.cache_dir or default_cache_dir()
    intrinsics = data.intrinsics
    build = functools.partial(VideoFolderDataset, data.root, intrinsics, size=tuple(data.size), stride=data.stride,
                              cache_dir=cache, progress=_decode_progress)
    return build(training), (build(validation) if validation else None)


def describe_data(data: DataConfig) -> str:
    """One line saying what a run trains and validates on (printed by ``asanet train``)."""
    dataset = resolved_dataset(data)
    if dataset == "kitti_raw":
        if not data.train_split:
            derived = derived_raw_split(str(data.root), data.stride, tuple(data.cameras))
            return (f"data: KITTI raw {data.root}, an Eigen-Zhou split derived from the folder: {len(derived.train)} "
                    f"training and {len(derived.val)} validation lines of {len(derived.drives)} drives (cameras "
                    f"{', '.join(data.cameras)}; {len(derived.test_drives)} Eigen test drives and "
                    f"{derived.static_frames} static frames left out; `asanet kitti-split` writes it to files)")
        train_split, val_split = raw_splits(data)
        return f"data: KITTI raw {data.root}, split {train_split}, validation {val_split or 'none'}"
    if dataset == "kitti_odometry":
        if data.train_split:
            val_split = data.val_split or _sibling_val_split(data.train_split)
            return (f"data: KITTI odometry layout {data.root}, split {data.train_split}, "
                    f"validation {val_split or 'none'}")
        training, validation = held_out_split(data)
        return (f"data: KITTI odometry layout {data.root}, sequences {', '.join(training)} (cameras "
                f"{', '.join(data.cameras)}), validation {', '.join(validation) or 'none'}")
    training, validation = video_split(data)
    return (f"data: videos {data.root}: training {', '.join(training)}; validation {', '.join(validation) or 'none'}; "
            f"decoded once into {data.cache_dir or default_cache_dir()}")


#: The dataset builders by :attr:`DataConfig.dataset`.
DATASET_BUILDERS = {"kitti_odometry": odometry_datasets, "kitti_raw": raw_datasets, "videos": video_datasets}


def build_datasets(data: DataConfig, seed: int) -> tuple[EpochIndexedSnippets, Optional[SnippetDataset]]:
    """The training snippets (augmented per :class:`DataConfig`) and the held-out ones (or None).

    Every file of every snippet, training and held-out, is checked to exist before this returns
    (:meth:`~asanet.data.snippets.SnippetDataset.check_files`), so a missing frame stops the run
    before its first step, named with the split line that needs it. The training snippets'
    camera at the network input (:meth:`~asanet.data.snippets.SnippetDataset.camera`) is
    ``.camera`` of the result, for the checkpoint.

    Raises:
        MissingFilesError (a FileNotFoundError): files the snippets need.
        FileNotFoundError / ValueError: the data is not what ``data`` describes.
    """
    train_set, val_set = DATASET_BUILDERS[resolved_dataset(data)](data)
    for dataset in (train_set, val_set):
        if dataset is not None:
            if len(dataset) == 0:
                raise ValueError(f"no snippets in {data.root} for this configuration")
            dataset.check_files()
    augmentation = SnippetAugmentation() if data.augment else None
    snippets = EpochIndexedSnippets(train_set, augmentation, seed)
    snippets.camera = train_set.camera()
    return snippets, val_set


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
