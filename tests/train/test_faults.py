"""Faults during training: SIGKILL (also mid-checkpoint), a full disk, damaged images, NaN, a dying
data worker. After each, the error names the file or the step, the last good checkpoint is
intact, and ``--resume`` from it reproduces the uninterrupted run bit for bit, so at most the
steps since that checkpoint are lost.

Each test records its faults in ``FAULTS`` (printed by ``-s``, for the issue's closing note).
"""

import contextlib
import errno
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from torch.utils.data import get_worker_info

from asanet.train import checkpoint as checkpoint_module
from asanet.train.checkpoint import checkpoint_path, load_checkpoint
from asanet.train.data import EpochIndexedSnippets
from asanet.train.trainer import Trainer, TrainingDiverged, train
from train_testing import (
    assert_same_weights,
    cli_arguments,
    final_weights,
    poison_samples,
    run_cli,
    subprocess_environment,
    tiny_config,
)

HERE = Path(__file__).resolve().parent
#: Seeds the random kill steps (fixed: the same faults on every run).
FAULT_SEED = 13
#: ``cli_arguments``: 2 phases x 4 steps, a checkpoint every 2 steps.
CLI_STEPS, CLI_CHECKPOINT_EVERY = 8, 2


def in_process_config(root, out, workers=0):
    """Phase 1, 2 epochs of 2 steps, a checkpoint at each epoch end (steps 2 and 4)."""
    return tiny_config(root, out, schedule={"phases": [1], "epochs_per_phase": [2], "max_steps_per_epoch": 2},
                       logging={"checkpoint_every": 0}, data={"workers": workers})


@pytest.fixture(scope="module")
def straight_in_process(tiny_data, tmp_path_factory):
    """The final weights of the in-process configuration, never interrupted."""
    out = tmp_path_factory.mktemp("straight_in_process") / "run"
    train(in_process_config(tiny_data, out))
    return final_weights(out), checkpoint_path(out).stat().st_size


def logged_steps(out: Path, after_line: int = 0) -> int:
    """The last step logged (in the lines after the first ``after_line``, the ones a resumed run added)."""
    log = out / "log.jsonl"
    if not log.is_file():
        return 0
    lines = [line for line in log.read_text().splitlines() if line.strip()][after_line:]
    return max((json.loads(line).get("step", 0) for line in lines), default=0)


def logged_lines(out: Path) -> int:
    return len([line for line in (out / "log.jsonl").read_text().splitlines() if line.strip()])


def stale_temporaries(out: Path) -> list:
    return sorted(checkpoint_path(out).parent.glob(".last.pt.*.tmp"))


def report(fault: str, **numbers) -> None:
    print(f"[fault] {fault}: " + ", ".join(f"{key} {value}" for key, value in numbers.items()))


def kill_when(process: subprocess.Popen, ready, timeout: float = 240, describe=lambda: "") -> None:
    """SIGKILLs ``process`` as soon as ``ready()`` holds (or at the timeout)."""
    deadline = time.time() + timeout
    try:
        while time.time() < deadline and process.poll() is None and not ready():
            time.sleep(0.02)
        assert process.poll() is None, f"the run ended before the fault: {describe()[-2000:]}"
        process.send_signal(signal.SIGKILL)
    finally:
        process.wait(timeout=60)


def test_sigkill_at_a_random_step_then_mid_checkpoint_then_resume_is_bitwise_the_uninterrupted_run(
    tiny_data, straight_run, tmp_path
):
    out = tmp_path / "run"
    arguments = cli_arguments(tiny_data, out)
    kill_step = random.Random(FAULT_SEED).randint(CLI_CHECKPOINT_EVERY + 1, CLI_STEPS - 2)

    # 1. SIGKILL after a random step.
    process = subprocess.Popen([sys.executable, "-m", "asanet.cli", "train", *arguments],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=subprocess_environment())
    kill_when(process, lambda: logged_steps(out) >= kill_step and checkpoint_path(out).is_file())
    reached = logged_steps(out)
    kept = load_checkpoint(checkpoint_path(out))["step"]  # loads: never a torn file
    # At most one checkpoint was being written when the kill came.
    assert kept % CLI_CHECKPOINT_EVERY == 0 and reached - kept <= 2 * CLI_CHECKPOINT_EVERY, (reached, kept)
    report("SIGKILL at a random step", killed_after_step=reached, checkpoint_step=kept, steps_lost=reached - kept)

    # 2. Resume; SIGKILL while the run's first checkpoint is half written.
    marker, errors, first_run_lines = tmp_path / "writing", tmp_path / "stderr.txt", logged_lines(out)
    with open(errors, "w") as stderr:
        process = subprocess.Popen(
            [sys.executable, str(HERE / "slow_checkpoint_writes.py"), str(marker), "train", *arguments,
             "--resume", str(checkpoint_path(out))],
            stdout=subprocess.DEVNULL, stderr=stderr, env=subprocess_environment(),
        )
        kill_when(process, marker.is_file, describe=errors.read_text)
    reached_again = logged_steps(out, after_line=first_run_lines)
    state = load_checkpoint(checkpoint_path(out))
    assert state["step"] == kept, "a half-written checkpoint replaced the good one"
    assert stale_temporaries(out), "the half-written temporary should be left beside last.pt"
    report("SIGKILL mid-checkpoint write", killed_after_step=reached_again, checkpoint_step=state["step"],
           steps_lost=reached_again - state["step"])

    # 3. Resume to the end: bitwise the uninterrupted run; the torn temporary is gone.
    resumed = run_cli(*arguments, "--resume", str(checkpoint_path(out)))
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert_same_weights(straight_run, final_weights(out))
    assert not stale_temporaries(out)


def try_tmpfs(folder: Path, size: int) -> bool:
    """Mounts a tmpfs of ``size`` bytes on ``folder`` (root only); whether it worked."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    folder.mkdir(parents=True, exist_ok=True)
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                            capture_output=True, text=True)
    return result.returncode == 0


@pytest.fixture
def size_limited_folder(tmp_path, straight_in_process, monkeypatch):
    """A folder where the first checkpoint fits and the second does not (the temporary of the new one
    beside the old one): a tmpfs of 1.5 checkpoints when this process may mount one, else the
    checkpoint writes fail with ENOSPC from the second on (a patched ``open_atomic``).

    Yields ``(folder, mechanism, make_room)``; ``make_room()`` lifts the limit.
    """
    _, checkpoint_bytes = straight_in_process
    folder = tmp_path / "small_disk"
    if try_tmpfs(folder, int(1.5 * checkpoint_bytes)):
        def make_room():
            subprocess.run(["mount", "-o", "remount,size=2g", str(folder)], check=True)

        yield folder, "tmpfs", make_room
        subprocess.run(["umount", str(folder)], check=False)
        return
    folder.mkdir()
    original = checkpoint_module.open_atomic
    saves = {"count": 0, "full": True}

    class FullDisk:
        def __init__(self, handle):
            self._handle = handle

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def __getattr__(self, name):
            return getattr(self._handle, name)

    @contextlib.contextmanager
    def open_atomic(path, mode="wb"):
        saves["count"] += 1
        with original(path, mode) as handle:
            yield FullDisk(handle) if saves["full"] and saves["count"] > 1 else handle

    monkeypatch.setattr(checkpoint_module, "open_atomic", open_atomic)
    yield folder, "ENOSPC injected into the checkpoint writes", lambda: saves.update(full=False)


def interrupted_then_resumed(config, error, fault: str, straight: dict, repair, steps_lost: int) -> BaseException:
    """Runs ``config`` until it raises ``error`` with a one-line message; the checkpoint of step 2
    (the first epoch's end) must be kept, complete and finite; after ``repair()`` the run resumed
    from it must end with bitwise the weights of the uninterrupted run ``straight``. Returns the error."""
    with pytest.raises(error) as caught:
        train(config)
    message = str(caught.value)
    assert "\n" not in message and "Traceback" not in message, message
    out = Path(config.logging.out)
    kept = load_checkpoint(checkpoint_path(out))
    assert kept["step"] == 2 and not stale_temporaries(out)
    assert all(bool(torch.isfinite(t.float()).all()) for t in kept["models"]["system"].values())
    report(fault, error=type(caught.value).__name__, checkpoint_step=2, steps_lost=steps_lost)
    repair()
    train(config, resume=checkpoint_path(out))
    assert_same_weights(straight, final_weights(out))
    return caught.value


def test_full_disk_while_checkpointing_names_the_file_and_keeps_the_good_checkpoint(
    tiny_data, straight_in_process, size_limited_folder
):
    folder, mechanism, make_room = size_limited_folder
    out = folder / "run"
    error = interrupted_then_resumed(in_process_config(tiny_data, out), OSError, f"full disk ({mechanism})",
                                     straight_in_process[0], make_room, steps_lost=2)  # the save of step 4 failed
    assert error.errno == errno.ENOSPC and str(checkpoint_path(out)) in str(error), str(error)


def damage(path: Path, how: str) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if how == "truncated" else os.urandom(len(data)))


def test_a_damaged_image_names_the_file_in_one_line_and_resume_continues(
    tiny_data, straight_in_process, tmp_path, monkeypatch
):
    """Truncated and garbage images, read by a DataLoader worker process (whose traceback torch pastes
    into the message; a read in the training process raises the same ValueError directly)."""
    data = tmp_path / "data"
    shutil.copytree(tiny_data, data)
    images = sorted(data.glob("sequences/*/image_2/*.png"))
    original_step = Trainer.train_step

    def damaging_step(self, *args, **kwargs):  # damage every image once epoch 1 (2 steps) is done
        values = original_step(self, *args, **kwargs)
        if self.step + 1 == 2:
            for index, image in enumerate(images):
                damage(image, "truncated" if index % 2 else "garbage")
        return values

    def repair():
        monkeypatch.undo()
        shutil.rmtree(data)
        shutil.copytree(tiny_data, data)

    monkeypatch.setattr(Trainer, "train_step", damaging_step)
    config = in_process_config(data, tmp_path / "run", workers=1)
    error = interrupted_then_resumed(config, ValueError, "truncated and garbage images (read by a worker)",
                                     straight_in_process[0], repair, steps_lost=0)
    assert any(str(image) in str(error) for image in images), str(error)


def test_nan_at_a_random_step_names_it_and_resume_from_the_kept_checkpoint_continues(
    tiny_data, straight_in_process, tmp_path, monkeypatch
):
    """The poisoned samples are counted: this also holds the trainer to loading no batch beyond
    ``max_steps_per_epoch``."""
    poisoned_step = random.Random(FAULT_SEED).randint(3, 4)  # in epoch 2, after the checkpoint of step 2
    poison_samples(monkeypatch, EpochIndexedSnippets, after=2 * (poisoned_step - 1))
    error = interrupted_then_resumed(in_process_config(tiny_data, tmp_path / "run"), TrainingDiverged,
                                     f"NaN in the batch of step {poisoned_step}", straight_in_process[0],
                                     monkeypatch.undo, steps_lost=poisoned_step - 1 - 2)
    assert re.search(rf"step {poisoned_step} \(phase 1, epoch 2\).*photometric", str(error)), str(error)


def test_a_dying_data_worker_names_the_step_and_resume_continues(tiny_data, straight_in_process, tmp_path,
                                                                 monkeypatch):
    original = EpochIndexedSnippets.__getitem__

    def dying(self, encoded):
        if get_worker_info() is not None and encoded // len(self) == 1:  # epoch 2's worker
            os.kill(os.getpid(), signal.SIGKILL)
        return original(self, encoded)

    monkeypatch.setattr(EpochIndexedSnippets, "__getitem__", dying)
    config = in_process_config(tiny_data, tmp_path / "run", workers=1)
    error = interrupted_then_resumed(config, ChildProcessError, "data worker SIGKILLed", straight_in_process[0],
                                     monkeypatch.undo, steps_lost=0)
    assert "step 3 (phase 1, epoch 2)" in str(error), str(error)
