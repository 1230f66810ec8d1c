"""Training checkpoints: atomic, self-checking files that let ``--resume`` continue exactly.

On disk, a run folder holds its resumable checkpoint at ``<run_dir>/checkpoints/last.pt``
(:func:`checkpoint_path`, :func:`latest_checkpoint`); other names in that folder (e.g.
``checkpoints/epoch_003.pt`` via ``checkpoint_path(run_dir, "epoch_003")``) are kept
snapshots that resuming ignores.

A checkpoint is one ``torch.save`` zip archive holding a dict. :func:`save_checkpoint` adds
``"format"`` (:data:`CHECKPOINT_FORMAT`) and ``"asanet_version"``; the trainer stores
(:data:`RESUME_KEYS`)::

    config     dict      the run's configuration, plain JSON-like values (str keys)
    models     dict      {name: state_dict}
    optimizer  dict      optimizer.state_dict()
    scheduler  dict      scheduler.state_dict()
    phase      int       training phase (docs/method.md, training)
    epoch      int       epoch index
    step       int       optimisation steps done
    sampler    dict      the data sampler's position
    rng        dict      capture_rng_state()
    metrics    dict      last logged scalars (plain floats)

Guarantees:

- Writes go through :func:`asanet._atomic.open_atomic`: streamed to a hidden temporary,
  fsync-ed, then renamed over the old file. A crash, ``SIGKILL`` or full disk while saving
  leaves the previous checkpoint intact; the temporary a kill leaves is deleted by the next
  save. A full disk surfaces as ``OSError(errno.ENOSPC)`` (not torch's opaque
  ``RuntimeError``).
- Every value is one ``torch.load(weights_only=True)`` accepts (tensors, dicts, lists, tuples,
  numbers, strings, bools, None); anything else (numpy scalars, say) is refused at save time.
- Model weights holding NaN or infinity are refused at save time, so a diverged run never
  replaces its last good checkpoint.
- Loading checks the zip's CRC-32s, the format number, the asanet version and (if given) the
  configuration, and says which one failed.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
import random
import warnings
import zipfile
from pathlib import Path
from typing import Any, Iterable, Union

import numpy as np
import torch

import asanet
from asanet._atomic import open_atomic, remove_stale_temporaries

PathLike = Union[str, os.PathLike]

CHECKPOINT_FORMAT = 1
"""Layout number of the checkpoint dict; bumped when a change makes old checkpoints unreadable."""

CHECKPOINT_FOLDER = "checkpoints"
LAST_CHECKPOINT_NAME = "last"
CHECKPOINT_SUFFIX = ".pt"

RESUME_KEYS = ("config", "models", "optimizer", "scheduler", "phase", "epoch", "step", "sampler", "rng")
"""What the trainer needs to resume exactly (``metrics`` is optional)."""

_REQUIRED_KEYS = ("format", "asanet_version", "config")
_MAX_LISTED_DIFFERENCES = 10
_MAX_REPR = 60
_MAX_REASON = 300

# Plain values torch.load(weights_only=True) reads back (checked on torch 2.13). Not accepted
# there: numpy scalars and arrays, frozenset, slice, range, namedtuples, dataclasses.
_LOADABLE_SCALARS = (type(None), bool, int, float, complex, str, bytes, torch.dtype, torch.device, torch.Size)
_CONFIG_SCALARS = (type(None), bool, int, float, str)


class CheckpointError(ValueError):
    """A checkpoint cannot be written or resumed from: unreadable, another version, another run."""


# ----------------------------------------------------------------------------------- paths


def checkpoint_path(run_dir: PathLike, name: str = LAST_CHECKPOINT_NAME) -> Path:
    """The checkpoint file ``<run_dir>/checkpoints/<name>.pt`` (the folder need not exist yet).

    Args:
        run_dir: the run's output folder.
        name: ``"last"`` (the one :func:`latest_checkpoint` resumes from) or a snapshot name
            such as ``"epoch_003"``; a plain file name without suffix or folders.
    """
    if not name or name in (".", "..") or "/" in name or os.sep in name:
        raise ValueError(f"checkpoint_path: name must be a plain file name such as 'last', got {name!r}")
    return Path(run_dir) / CHECKPOINT_FOLDER / f"{name}{CHECKPOINT_SUFFIX}"


def latest_checkpoint(run_dir: PathLike) -> Path | None:
    """The checkpoint to resume ``run_dir`` from (``checkpoints/last.pt``), or None if there is none.

    Only existence is checked; :func:`load_checkpoint` validates the content.
    """
    path = checkpoint_path(run_dir)
    return path if path.is_file() else None


# ------------------------------------------------------------------------------------- RNG


def capture_rng_state() -> dict:
    """The global random generators' states, as values ``torch.load(weights_only=True)`` reads.

    Returns:
        ``{"torch": uint8 tensor (CPU generator), "cuda": [uint8 tensor per device] (empty
        unless CUDA is initialised), "numpy": {"bit_generator": "MT19937", "keys": int64
        tensor (624,), "position": int, "has_gauss": int, "cached_gaussian": float},
        "python": {"version": int, "internal": [int] (625), "gauss_next": float | None}}``.
    """
    numpy_state = np.random.get_state()
    if not isinstance(numpy_state, tuple):
        raise TypeError(
            f"capture_rng_state: numpy's global generator is {numpy_state.get('bit_generator')!r}; "
            "only the default MT19937 is supported"
        )
    bit_generator, keys, position, has_gauss, cached_gaussian = numpy_state
    python_version, python_internal, gauss_next = random.getstate()
    cuda_states = []
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        cuda_states = [state.cpu() for state in torch.cuda.get_rng_state_all()]
    return {
        "torch": torch.get_rng_state(),
        "cuda": cuda_states,
        "numpy": {
            "bit_generator": str(bit_generator),
            "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64).copy()),
            "position": int(position),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached_gaussian),
        },
        "python": {
            "version": int(python_version),
            "internal": [int(value) for value in python_internal],
            "gauss_next": gauss_next,
        },
    }


def restore_rng_state(state: dict) -> None:
    """Sets the global generators of torch, CUDA, numpy and Python from :func:`capture_rng_state`.

    CUDA states are restored for as many devices as both the capture and this machine have;
    a warning says when some cannot be (e.g. a GPU run resumed without CUDA).

    Raises:
        CheckpointError: ``state`` lacks one of the generators or has the wrong layout.
    """
    missing = [key for key in ("torch", "numpy", "python") if not isinstance(state, dict) or key not in state]
    if missing:
        found = sorted(state) if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(
            "restore_rng_state: expected a dict from capture_rng_state() with keys torch, numpy, python; "
            f"missing {missing} (found {found})"
        )
    try:
        torch.set_rng_state(state["torch"].cpu().to(torch.uint8))
        numpy_state = state["numpy"]
        np.random.set_state(
            (
                numpy_state["bit_generator"],
                numpy_state["keys"].cpu().numpy().astype(np.uint32),
                int(numpy_state["position"]),
                int(numpy_state["has_gauss"]),
                float(numpy_state["cached_gaussian"]),
            )
        )
        python_state = state["python"]
        internal = tuple(int(value) for value in python_state["internal"])
        random.setstate((int(python_state["version"]), internal, python_state["gauss_next"]))
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError) as error:
        raise CheckpointError(
            f"restore_rng_state: malformed generator state ({type(error).__name__}: {error})"
        ) from error
    cuda_states = list(state.get("cuda") or [])
    if not cuda_states:
        return
    available = torch.cuda.device_count() if torch.cuda.is_available() else 0
    for device, device_state in enumerate(cuda_states[:available]):
        torch.cuda.set_rng_state(device_state.cpu().to(torch.uint8), device=device)
    if available < len(cuda_states):
        warnings.warn(
            f"restore_rng_state: the checkpoint has CUDA generator states for {len(cuda_states)} device(s), "
            f"this machine has {available}; the others are not restored, so the run will not repeat exactly",
            RuntimeWarning,
            stacklevel=2,
        )


# ------------------------------------------------------------------------------------ save


def save_checkpoint(path: PathLike, state: dict, *, check_finite: bool = True) -> None:
    """Writes ``state`` (plus ``format`` and ``asanet_version``) to ``path`` atomically.

    The archive is streamed through :func:`asanet._atomic.open_atomic` (no second copy in
    memory); the folder is created if missing, and temporaries left beside ``path`` by killed
    earlier saves are deleted first (one writer per path). Nothing is written, and an
    existing ``path`` is kept, whenever this raises.

    Args:
        path: the checkpoint file, usually :func:`checkpoint_path` ``(run_dir)``.
        state: a dict with at least ``"config"`` (a dict of plain JSON-like values with str
            keys); usually the :data:`RESUME_KEYS` (see the module docstring). ``state`` itself
            is not modified.
        check_finite: refuse model weights (floating tensors under ``state["models"]``)
            holding NaN or infinity, so a diverged run keeps its last good checkpoint.

    Raises:
        CheckpointError: no ``"config"``, or non-finite model weights.
        TypeError: ``state`` is not a dict, ``config`` holds a non-JSON value, or a value
            ``torch.load(weights_only=True)`` could not read back (the message names it).
        OSError: writing failed (``errno.ENOSPC`` for a full disk), naming ``path``.
    """
    path = Path(path)
    record = _checked_record(path, state, check_finite)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    crc_was_off = not torch.serialization.get_crc32_options()
    if crc_was_off:
        torch.serialization.set_crc32_options(True)  # load_checkpoint verifies them
    try:
        _write_record(path, record)
    except OSError as error:
        if error.filename is not None:
            raise
        # A failed write names no file ("[Errno 28] No space left on device"): name the checkpoint.
        if error.errno is None:
            raise OSError(f"{path}: {error}") from error
        raise OSError(error.errno, error.strerror, str(path)) from error
    finally:
        if crc_was_off:
            torch.serialization.set_crc32_options(False)


def _checked_record(path: Path, state: object, check_finite: bool) -> dict:
    """``state`` with ``format`` and ``asanet_version``, once it is known that
    ``torch.load(weights_only=True)`` can read it back (see :func:`save_checkpoint`)."""
    if not isinstance(state, dict):
        raise TypeError(f"save_checkpoint({path}): state must be a dict, got {type(state).__name__}")
    if "config" not in state:
        raise CheckpointError(
            f"save_checkpoint({path}): state has no 'config' entry (found {sorted(map(str, state))}); "
            "it is what --resume checks"
        )
    config = state["config"]
    if dataclasses.is_dataclass(config) or not isinstance(config, dict):
        raise TypeError(
            f"save_checkpoint({path}): state['config'] must be a dict of plain values "
            f"(e.g. dataclasses.asdict(config)), got {type(config).__name__}"
        )
    _check_config_values(config, "config", path)
    record = {**state, "format": CHECKPOINT_FORMAT, "asanet_version": asanet.__version__}
    _check_loadable(record, "", path)
    if check_finite:
        _check_models_finite(state.get("models"), path)
    return record


def _write_record(path: Path, record: dict) -> None:
    """Streams ``record`` into ``path`` through :func:`asanet._atomic.open_atomic`."""
    with open_atomic(path) as handle:
        recorder = _WriteErrorRecorder(handle)
        try:
            torch.save(record, recorder)
        except Exception as error:
            # torch's zip writer swallows the file's own exception and raises an opaque
            # RuntimeError ("unexpected pos ..."): surface the real one (e.g. ENOSPC).
            if recorder.error is not None and recorder.error is not error:
                raise recorder.error from error
            raise


class _WriteErrorRecorder:
    """Forwards ``write``/``flush`` to a file and remembers the first exception ``write`` raised."""

    def __init__(self, handle) -> None:
        self._handle = handle
        self.error: BaseException | None = None

    def write(self, data) -> int:
        try:
            return self._handle.write(data)
        except BaseException as error:
            if self.error is None:
                self.error = error
            raise

    def flush(self) -> None:
        self._handle.flush()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._handle, name)


def _check_config_values(value: Any, where: str, path: Path) -> None:
    """Raises TypeError naming the first entry of a config that is not a plain JSON-like value."""
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise TypeError(
                    f"save_checkpoint({path}): {where} has a key {key!r} of type {type(key).__name__}; "
                    "config keys must be str"
                )
            _check_config_values(item, f"{where}.{key}", path)
    elif isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            _check_config_values(item, f"{where}[{index}]", path)
    elif type(value) not in _CONFIG_SCALARS:
        raise TypeError(
            f"save_checkpoint({path}): {where} is a {type(value).__module__}.{type(value).__qualname__}; "
            "config values must be None, bool, int, float, str, or lists/dicts of them"
        )


def _check_loadable(value: Any, where: str, path: Path) -> None:
    """Raises TypeError naming the first value ``torch.load(weights_only=True)`` would refuse."""
    if isinstance(value, torch.Tensor):
        return
    kind = type(value)
    if kind in _LOADABLE_SCALARS:
        return
    if kind in (dict, collections.OrderedDict):
        for key, item in value.items():
            if type(key) not in _LOADABLE_SCALARS:
                raise TypeError(
                    f"save_checkpoint({path}): state{where} has a key of type {type(key).__name__}, "
                    "which torch.load(weights_only=True) cannot read back"
                )
            _check_loadable(item, f"{where}[{key!r}]", path)
        return
    if kind in (list, tuple, set):
        for index, item in enumerate(value):
            _check_loadable(item, f"{where}[{index}]", path)
        return
    raise TypeError(
        f"save_checkpoint({path}): state{where} is a {kind.__module__}.{kind.__qualname__}, which "
        "torch.load(weights_only=True) cannot read back; convert it "
        "(float(x), x.tolist(), torch.as_tensor(x))"
    )


def _check_models_finite(models: Any, path: Path) -> None:
    """Raises CheckpointError naming the first floating tensor under ``models`` with NaN or inf."""

    def visit(value: Any, where: str) -> None:
        if isinstance(value, torch.Tensor):
            if (value.is_floating_point() or value.is_complex()) and not bool(torch.isfinite(value).all()):
                raise CheckpointError(
                    f"save_checkpoint({path}): not saved, {where} holds NaN or infinite values; "
                    "the previous checkpoint is kept (check_finite=False saves anyway)"
                )
        elif isinstance(value, dict):
            for key, item in value.items():
                visit(item, f"{where}.{key}")
        elif isinstance(value, (list, tuple)):
            for index, item in enumerate(value):
                visit(item, f"{where}[{index}]")

    visit(models, "models")


# ------------------------------------------------------------------------------------ load


def load_checkpoint(
    path: PathLike,
    *,
    expected_config: dict | None = None,
    map_location: Any = "cpu",
    required_keys: Iterable[str] = (),
) -> dict:
    """Reads and validates a checkpoint written by :func:`save_checkpoint`.

    Args:
        path: the checkpoint file.
        expected_config: the configuration of the run being resumed; if given, it must equal
            the checkpoint's (tuples and lists compare equal, bools and ints do not).
        map_location: passed to ``torch.load`` (where tensors land).
        required_keys: entries the caller needs besides ``format``, ``asanet_version`` and
            ``config`` (the trainer passes :data:`RESUME_KEYS`).

    Returns:
        The checkpoint dict, loaded with ``torch.load(weights_only=True)``.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        CheckpointError: the file is truncated or corrupt, lacks entries, was written by
            another checkpoint format or asanet version, or with another configuration.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(2, f"{path}: no checkpoint there", str(path))
    unreadable = f"{path}: not a readable asanet checkpoint (truncated or corrupt?)"
    _verify_archive(path, unreadable)
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except (PermissionError, IsADirectoryError, MemoryError):
        raise
    except Exception as error:
        raise CheckpointError(f"{unreadable}: {_reason(error)}") from error

    _check_entries(path, checkpoint, required_keys)
    if expected_config is not None:
        check_same_config(checkpoint["config"], expected_config, path)
    return checkpoint


def _check_entries(path: Path, checkpoint: object, required_keys: Iterable[str]) -> None:
    """A loaded checkpoint is a dict of this format and version with every entry required."""
    if not isinstance(checkpoint, dict):
        raise CheckpointError(f"{path}: not an asanet checkpoint: holds a {type(checkpoint).__name__}, expected a dict")
    missing = [key for key in (*_REQUIRED_KEYS, *required_keys) if key not in checkpoint]
    unmarked = [repr(key) for key in ("format", "asanet_version") if key in missing]
    if unmarked:
        raise CheckpointError(
            f"{path}: not an asanet checkpoint: no {' / '.join(unmarked)} entry "
            f"(found {sorted(map(str, checkpoint))[:12]})"
        )
    written_format, written_version = checkpoint["format"], checkpoint["asanet_version"]
    if written_format != CHECKPOINT_FORMAT or written_version != asanet.__version__:
        raise CheckpointError(
            f"{path}: written by asanet {written_version} (checkpoint format {written_format}); "
            f"this is asanet {asanet.__version__} (format {CHECKPOINT_FORMAT}). A run resumes only "
            f"with the version that wrote it: install asanet {written_version}, or start a new run"
        )
    if missing:
        raise CheckpointError(
            f"{path}: incomplete checkpoint: missing {missing} (found {sorted(map(str, checkpoint))})"
        )
    if not isinstance(checkpoint["config"], dict):
        raise CheckpointError(f"{path}: 'config' is a {type(checkpoint['config']).__name__}, expected a dict")


def _verify_archive(path: Path, unreadable: str) -> None:
    """Raises CheckpointError unless ``path`` is a complete zip whose CRC-32s all match.

    torch.load notices a lost end (truncation) but not damaged tensor bytes; the CRCs do.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
    except (PermissionError, IsADirectoryError):
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError, RuntimeError) as error:
        raise CheckpointError(
            f"{unreadable}: not a complete zip archive, which torch.save writes ({_reason(error)})"
        ) from error
    except Exception as error:  # zlib.error and friends from a damaged member
        raise CheckpointError(f"{unreadable}: {_reason(error)}") from error
    if damaged is not None:
        raise CheckpointError(f"{unreadable}: CRC-32 mismatch in member {damaged!r}")


def _reason(error: BaseException) -> str:
    """A one-line summary of a (possibly very long) torch.load error."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    pointed = [line for line in lines if "WeightsUnpickler error" in line]
    text = (pointed or lines or [""])[0]
    if len(text) > _MAX_REASON:
        text = text[:_MAX_REASON] + "..."
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def check_same_config(saved: dict, expected: dict, path: Path) -> None:
    """Raises CheckpointError listing (dotted keys) where two configurations differ."""
    if dataclasses.is_dataclass(expected) or not isinstance(expected, dict):
        raise TypeError(
            f"load_checkpoint({path}): expected_config must be a dict (e.g. dataclasses.asdict(config)), "
            f"got {type(expected).__name__}"
        )
    saved_flat, expected_flat = _flatten(saved), _flatten(expected)
    missing = object()
    differences = []
    for key in sorted(set(saved_flat) | set(expected_flat)):
        old, new = saved_flat.get(key, missing), expected_flat.get(key, missing)
        if old is missing or new is missing or not _same_value(old, new):
            shown_old = "<absent>" if old is missing else _short_repr(old)
            shown_new = "<absent>" if new is missing else _short_repr(new)
            differences.append(f"  {key}: checkpoint={shown_old} now={shown_new}")
    if not differences:
        return
    listed = differences[:_MAX_LISTED_DIFFERENCES]
    if len(differences) > len(listed):
        listed.append(f"  ... and {len(differences) - len(listed)} more")
    raise CheckpointError(
        f"{path}: written with another configuration ({len(differences)} key(s) differ):\n"
        + "\n".join(listed)
        + "\nResume with the configuration the checkpoint was written with, "
        "or start a new run in another folder"
    )


def _flatten(config: dict, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``; empty dicts stay as leaves."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            flat.update(_flatten(value, dotted + "."))
        else:
            flat[dotted] = value
    return flat


def _same_value(first: Any, second: Any) -> bool:
    """Config equality: tuples equal lists, NaN equals NaN, a bool never equals a number."""
    if isinstance(first, (list, tuple)) and isinstance(second, (list, tuple)):
        return len(first) == len(second) and all(_same_value(a, b) for a, b in zip(first, second, strict=True))
    if isinstance(first, dict) and isinstance(second, dict):
        return first.keys() == second.keys() and all(_same_value(first[key], second[key]) for key in first)
    if isinstance(first, bool) or isinstance(second, bool):
        return type(first) is type(second) and first == second
    if isinstance(first, float) and isinstance(second, float) and math.isnan(first) and math.isnan(second):
        return True
    return first == second


def _short_repr(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= _MAX_REPR else text[: _MAX_REPR - 3] + "..."
