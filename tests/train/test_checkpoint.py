"""asanet.train.checkpoint: exact round trips, weights_only loading, refusals, crash safety."""

from __future__ import annotations

import contextlib
import errno
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import asanet
from asanet import _atomic
from asanet.train import checkpoint as checkpoint_module
from asanet.train.checkpoint import (
    CHECKPOINT_FORMAT,
    RESUME_KEYS,
    CheckpointError,
    capture_rng_state,
    checkpoint_path,
    latest_checkpoint,
    load_checkpoint,
    restore_rng_state,
    save_checkpoint,
)

CONFIG = {"seed": 3, "optim": {"lr": 1e-3, "betas": [0.9, 0.999]}, "data": {"size": [8, 16], "name": "synthetic"}}


def _make_training(seed: int = 0):
    torch.manual_seed(seed)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.BatchNorm1d(8), torch.nn.ReLU(), torch.nn.Linear(8, 2))
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, step_size=1, gamma=0.5)
    return model, optimizer, scheduler


def _train_step(model, optimizer, scheduler) -> None:
    """One step whose data come from all three global generators (as a data pipeline's would)."""
    inputs = torch.randn(6, 4) + float(np.random.rand()) + random.random()
    loss = model(inputs).square().mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    scheduler.step()


def _state(model, optimizer, scheduler, step: int = 1) -> dict:
    return {
        "config": CONFIG,
        "models": {"depth": model.state_dict()},
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "phase": 1,
        "epoch": 0,
        "step": step,
        "sampler": {"epoch": 0, "position": 6, "seed": 3},
        "rng": capture_rng_state(),
        "metrics": {"loss": 0.25},
    }


def _assert_same_tree(first, second, where="state"):
    assert type(first) is type(second), where
    if isinstance(first, torch.Tensor):
        assert first.dtype == second.dtype and first.shape == second.shape, where
        assert torch.equal(first, second), where
    elif isinstance(first, dict):
        assert first.keys() == second.keys(), where
        for key in first:
            _assert_same_tree(first[key], second[key], f"{where}[{key!r}]")
    elif isinstance(first, (list, tuple)):
        assert len(first) == len(second), where
        for index, (a, b) in enumerate(zip(first, second, strict=True)):
            _assert_same_tree(a, b, f"{where}[{index}]")
    else:
        assert first == second, where


def _good_checkpoint(path: Path, step: int = 1) -> dict:
    model, optimizer, scheduler = _make_training()
    _train_step(model, optimizer, scheduler)
    state = _state(model, optimizer, scheduler, step)
    save_checkpoint(path, state)
    return state


def _leftovers(folder: Path) -> list[str]:
    return sorted(entry.name for entry in folder.iterdir() if entry.name.endswith(".tmp"))


# ------------------------------------------------------------------------------ round trips


def test_round_trip_is_bitwise_and_training_continues_exactly(tmp_path):
    model, optimizer, scheduler = _make_training()
    _train_step(model, optimizer, scheduler)
    state = _state(model, optimizer, scheduler)
    path = checkpoint_path(tmp_path / "run")
    save_checkpoint(path, state)
    assert latest_checkpoint(tmp_path / "run") == path == tmp_path / "run" / "checkpoints" / "last.pt"

    loaded = load_checkpoint(path, expected_config=CONFIG, required_keys=RESUME_KEYS)
    assert loaded["format"] == CHECKPOINT_FORMAT and loaded["asanet_version"] == asanet.__version__
    assert "format" not in state  # the caller's dict is left alone
    _assert_same_tree({key: state[key] for key in state}, {key: loaded[key] for key in state})
    _assert_same_tree(loaded, torch.load(path, weights_only=True))

    _train_step(model, optimizer, scheduler)  # the original run goes on from the capture
    resumed_model, resumed_optimizer, resumed_scheduler = _make_training(seed=1)  # reseeds torch
    resumed_model.load_state_dict(loaded["models"]["depth"])
    resumed_optimizer.load_state_dict(loaded["optimizer"])
    resumed_scheduler.load_state_dict(loaded["scheduler"])
    restore_rng_state(loaded["rng"])
    _train_step(resumed_model, resumed_optimizer, resumed_scheduler)
    _assert_same_tree(model.state_dict(), resumed_model.state_dict())
    _assert_same_tree(optimizer.state_dict(), resumed_optimizer.state_dict())
    assert scheduler.state_dict() == resumed_scheduler.state_dict()


def test_rng_round_trip_for_torch_numpy_and_python(tmp_path):
    np.random.standard_normal(1)  # leaves a cached Gaussian in numpy's legacy state
    random.gauss(0.0, 1.0)  # and in Python's

    def draw():
        return (
            torch.rand(5).tolist(),
            np.random.standard_normal(3).tolist(),
            np.random.randint(0, 1 << 30, 4).tolist(),
            [random.random() for _ in range(3)],
            random.gauss(0.0, 1.0),
        )

    state = capture_rng_state()
    first = draw()
    save_checkpoint(tmp_path / "rng.pt", {"config": {}, "rng": state})
    restore_rng_state(state)
    assert draw() == first
    restore_rng_state(load_checkpoint(tmp_path / "rng.pt")["rng"])
    assert draw() == first
    assert state["numpy"]["keys"].dtype == torch.int64 and state["numpy"]["keys"].shape == (624,)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_rng_round_trip():
    torch.cuda.init()
    state = capture_rng_state()
    assert len(state["cuda"]) == torch.cuda.device_count()
    first = torch.rand(5, device="cuda").cpu()
    restore_rng_state(state)
    assert torch.equal(torch.rand(5, device="cuda").cpu(), first)


def test_malformed_rng_state_is_refused():
    with pytest.raises(CheckpointError, match="missing \\['numpy', 'python'\\]"):
        restore_rng_state({"torch": torch.get_rng_state()})


# ------------------------------------------------------------------------ unreadable files


def test_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.pt"):
        load_checkpoint(tmp_path / "nowhere.pt")
    assert latest_checkpoint(tmp_path) is None


@pytest.mark.parametrize("damage", ["truncated", "random", "empty", "flipped"])
def test_damaged_file_is_a_clear_error(tmp_path, damage):
    path = tmp_path / "last.pt"
    save_checkpoint(path, {"config": CONFIG, "models": {"depth": {"weight": torch.linspace(0, 1, 100_000)}}})
    data = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "random":
        path.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    elif damage == "empty":
        path.write_bytes(b"")
    else:  # one byte inside the tensor's data: torch.load alone would not notice
        middle = len(data) // 2
        path.write_bytes(data[:middle] + bytes([data[middle] ^ 0xFF]) + data[middle + 1 :])
    with pytest.raises(CheckpointError, match="not a readable asanet checkpoint") as caught:
        load_checkpoint(path)
    assert str(path) in str(caught.value)
    if damage == "flipped":
        assert "CRC" in str(caught.value)


def test_other_torch_files_are_refused(tmp_path):
    torch.save({"state_dict": {"weight": torch.zeros(2)}}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not an asanet checkpoint: no 'format'"):
        load_checkpoint(tmp_path / "foreign.pt")
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(CheckpointError, match="holds a list"):
        load_checkpoint(tmp_path / "list.pt")
    unsafe = {"config": {}, "format": 1, "asanet_version": asanet.__version__, "array": np.zeros(2)}
    torch.save(unsafe, tmp_path / "numpy.pt")
    with pytest.raises(CheckpointError, match="not a readable asanet checkpoint.*numpy"):
        load_checkpoint(tmp_path / "numpy.pt")


# ------------------------------------------------------------------------------- refusals


def test_another_version_or_format_is_refused(tmp_path, monkeypatch):
    with monkeypatch.context() as patch:
        patch.setattr(asanet, "__version__", "0.0.9")
        save_checkpoint(tmp_path / "old.pt", {"config": CONFIG})
    with pytest.raises(CheckpointError) as caught:
        load_checkpoint(tmp_path / "old.pt")
    message = str(caught.value)
    assert str(tmp_path / "old.pt") in message and "written by asanet 0.0.9" in message
    assert f"this is asanet {asanet.__version__}" in message and "start a new run" in message

    with monkeypatch.context() as patch:
        patch.setattr(checkpoint_module, "CHECKPOINT_FORMAT", CHECKPOINT_FORMAT + 1)
        save_checkpoint(tmp_path / "future.pt", {"config": CONFIG})
    with pytest.raises(CheckpointError, match=f"checkpoint format {CHECKPOINT_FORMAT + 1}"):
        load_checkpoint(tmp_path / "future.pt")


def test_another_configuration_is_refused_with_the_differing_keys(tmp_path):
    save_checkpoint(tmp_path / "last.pt", {"config": CONFIG})
    same = {"seed": 3, "optim": {"lr": 1e-3, "betas": (0.9, 0.999)}, "data": {"size": (8, 16), "name": "synthetic"}}
    load_checkpoint(tmp_path / "last.pt", expected_config=same)  # tuples and lists compare equal

    other = {"seed": 3, "optim": {"lr": 2e-3, "betas": [0.9, 0.999]}, "data": {"size": [8, 32]}, "new": True}
    with pytest.raises(CheckpointError) as caught:
        load_checkpoint(tmp_path / "last.pt", expected_config=other)
    message = str(caught.value)
    assert "4 key(s) differ" in message
    assert "optim.lr: checkpoint=0.001 now=0.002" in message
    assert "data.size: checkpoint=[8, 16] now=[8, 32]" in message
    assert "data.name: checkpoint='synthetic' now=<absent>" in message
    assert "new: checkpoint=<absent> now=True" in message
    assert "seed" not in message and "start a new run" in message

    many = {f"key{index:02d}": index for index in range(15)}
    with pytest.raises(CheckpointError, match=r"(?s)20 key\(s\) differ.*and 10 more"):
        load_checkpoint(tmp_path / "last.pt", expected_config=many)


def test_missing_required_entries_are_named(tmp_path):
    save_checkpoint(tmp_path / "last.pt", {"config": CONFIG, "step": 4})
    with pytest.raises(CheckpointError, match="missing \\['models'"):
        load_checkpoint(tmp_path / "last.pt", required_keys=RESUME_KEYS)


def test_save_refuses_what_could_not_be_resumed(tmp_path):
    path = tmp_path / "last.pt"
    with pytest.raises(CheckpointError, match="no 'config'"):
        save_checkpoint(path, {"models": {}})
    with pytest.raises(TypeError, match=r"config\.optim\.lr is a torch\.Tensor"):
        save_checkpoint(path, {"config": {"optim": {"lr": torch.tensor(1.0)}}})
    with pytest.raises(TypeError, match=r"state\['metrics'\]\['loss'\] is a numpy\.float32"):
        save_checkpoint(path, {"config": {}, "metrics": {"loss": np.float32(0.5)}})
    assert not path.exists() and not list(tmp_path.iterdir())


def test_non_finite_weights_keep_the_last_good_checkpoint(tmp_path):
    path = tmp_path / "last.pt"
    _good_checkpoint(path, step=5)
    model, optimizer, scheduler = _make_training()
    with torch.no_grad():
        model[0].weight[0, 0] = float("nan")
    with pytest.raises(CheckpointError, match=r"models\.depth\.0\.weight holds NaN"):
        save_checkpoint(path, _state(model, optimizer, scheduler, step=6))
    assert load_checkpoint(path)["step"] == 5 and _leftovers(tmp_path) == []


# ---------------------------------------------------------------------- failures mid-write


def test_full_disk_in_torch_save_keeps_the_old_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    _good_checkpoint(path, step=1)

    def partial_save(obj, handle, *args, **kwargs):
        handle.write(b"PK\x03\x04" + b"\0" * 10_000)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", partial_save)
    with pytest.raises(OSError) as caught:
        save_checkpoint(path, {"config": CONFIG, "step": 2})
    assert caught.value.errno == errno.ENOSPC
    monkeypatch.undo()
    assert load_checkpoint(path)["step"] == 1 and _leftovers(tmp_path) == []


def test_full_disk_under_the_real_writer_surfaces_enospc(tmp_path, monkeypatch):
    """torch's zip writer would turn the file's OSError into an opaque RuntimeError."""
    path = tmp_path / "last.pt"
    _good_checkpoint(path, step=1)
    real_open_atomic = checkpoint_module.open_atomic

    class DiskFillsUp:
        def __init__(self, handle, capacity):
            self.handle, self.capacity = handle, capacity

        def write(self, data):
            if len(data) > self.capacity:
                self.handle.write(bytes(data)[: self.capacity])
                self.capacity = 0
                raise OSError(errno.ENOSPC, "No space left on device")
            self.capacity -= len(data)
            return self.handle.write(data)

        def __getattr__(self, name):
            return getattr(self.handle, name)

    @contextlib.contextmanager
    def open_on_small_disk(target, mode="wb"):
        with real_open_atomic(target, mode) as handle:
            yield DiskFillsUp(handle, capacity=3000)

    monkeypatch.setattr(checkpoint_module, "open_atomic", open_on_small_disk)
    with pytest.raises(OSError) as caught:
        save_checkpoint(path, {"config": CONFIG, "step": 2, "models": {"depth": {"weight": torch.ones(9999)}}})
    assert caught.value.errno == errno.ENOSPC
    assert load_checkpoint(path)["step"] == 1 and _leftovers(tmp_path) == []


def test_open_atomic_fsyncs_and_cleans_up(tmp_path, monkeypatch):
    target = tmp_path / "blob.bin"
    target.write_bytes(b"old")
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(_atomic.os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd)))
    with _atomic.open_atomic(target) as handle:
        handle.write(b"new ")
        handle.write(memoryview(b"content"))
        assert target.read_bytes() == b"old"
    assert target.read_bytes() == b"new content" and len(synced) == 2  # the file, then its folder

    with pytest.raises(RuntimeError, match="boom"):
        with _atomic.open_atomic(target) as handle:
            handle.write(b"half")
            raise RuntimeError("boom")
    assert target.read_bytes() == b"new content"
    assert sorted(entry.name for entry in tmp_path.iterdir()) == ["blob.bin"]
    with pytest.raises(ValueError, match="mode must be 'wb'"):
        with _atomic.open_atomic(target, "w"):
            pass


def test_stale_temporaries_are_removed_by_the_next_save(tmp_path):
    path = checkpoint_path(tmp_path)
    path.parent.mkdir()
    stale = path.with_name(f".{path.name}.0123abcd.tmp")
    stale.write_bytes(b"left by a killed save")
    unrelated = path.with_name(".other.pt.0123abcd.tmp")
    unrelated.write_bytes(b"")
    save_checkpoint(path, {"config": {}})
    assert not stale.exists() and unrelated.exists() and load_checkpoint(path)["config"] == {}


_STALLED_WRITER = """
import sys
from pathlib import Path

import torch

sys.path.insert(0, sys.argv[4])
from slow_checkpoint_writes import stall_first_write
from asanet.train.checkpoint import save_checkpoint

path, numel, stall_after = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
stall_first_write(path.with_name("stalled"), stall_after)
weight = torch.arange(numel, dtype=torch.float32) + 1
save_checkpoint(path, {"config": {"run": "kill"}, "models": {"big": {"weight": weight}}, "step": 1})
"""


def _kill_when_stalled(writer: subprocess.Popen, marker: Path, timeout: float = 120.0) -> None:
    """SIGKILLs ``writer`` once its checkpoint write has stalled (``marker`` exists)."""
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline and not marker.is_file() and writer.poll() is None:
            time.sleep(0.02)
        assert writer.poll() is None, f"the writer ended before its write stalled: {writer.stderr.read()}"
        assert marker.is_file(), "the writer's checkpoint write did not stall in time"
        writer.send_signal(signal.SIGKILL)
    finally:
        writer.wait(timeout=60)
        writer.stderr.close()


@pytest.mark.parametrize("where", ["header", "middle", "end"])
def test_sigkill_while_saving_leaves_a_loadable_checkpoint(tmp_path, where):
    """Kills a process whose save of a 32 MB checkpoint stalls part-way (near its start, in its
    middle, before its last bytes): the previous checkpoint still loads, bitwise, with at most the
    torn temporary beside it, which the next save removes."""
    numel = 8 * 1024 * 1024
    weight = torch.arange(numel, dtype=torch.float32)
    path = tmp_path / "last.pt"
    save_checkpoint(path, {"config": {"run": "kill"}, "models": {"big": {"weight": weight}}, "step": 0})
    size = path.stat().st_size
    stall_after = {"header": 512, "middle": size // 2, "end": size - 4096}[where]
    environment = {**os.environ, "PYTHONPATH": str(Path(asanet.__file__).resolve().parents[1])}
    writer = subprocess.Popen(
        [sys.executable, "-c", _STALLED_WRITER, str(path), str(numel), str(stall_after), str(Path(__file__).parent)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=environment,
    )
    _kill_when_stalled(writer, tmp_path / "stalled")
    leftovers = _leftovers(tmp_path)
    assert len(leftovers) == 1, leftovers  # the torn temporary, never last.pt itself
    assert (tmp_path / leftovers[0]).stat().st_size <= stall_after
    loaded = load_checkpoint(path, expected_config={"run": "kill"})
    assert loaded["step"] == 0 and torch.equal(loaded["models"]["big"]["weight"], weight)
    save_checkpoint(path, {"config": {"run": "kill"}, "step": 2})
    assert _leftovers(tmp_path) == [] and load_checkpoint(path)["step"] == 2
