"""A process whose first checkpoint write stalls part-way, to be SIGKILLed mid-write at a chosen byte.

    python slow_checkpoint_writes.py MARKER train ARGS...      (test_faults.py: ``asanet train``)

Once the first checkpoint of this process has streamed ``STALL_AFTER`` bytes (or the bytes given
to :func:`stall_first_write`) into its temporary file, ``MARKER`` is written and the write
stalls, so that the test can SIGKILL the process while the checkpoint is half written, at a
place that does not depend on the machine's speed. Later writes are not slowed.
test_checkpoint.py imports :func:`stall_first_write` for a writer of its own.
"""

import contextlib
import sys
import time
from pathlib import Path

import asanet.train.checkpoint as checkpoint
from asanet.cli import main

#: Bytes written before the stall (the checkpoint is ~360 MB).
STALL_AFTER = 8 * 2**20


class StallingFile:
    """Forwards to a file; the write that would pass ``stall_after`` bytes marks ``marker`` and
    sleeps instead (so the file holds at most ``stall_after`` bytes)."""

    def __init__(self, handle, marker: Path, stall_after: int = STALL_AFTER) -> None:
        self._handle, self._marker, self._written = handle, marker, 0
        self._stall_after = stall_after

    def write(self, data) -> int:
        self._written += len(data)
        if self._written > self._stall_after:
            self._marker.write_text(f"{self._written} bytes written\n")
            time.sleep(600)
        return self._handle.write(data)

    def __getattr__(self, name):
        return getattr(self._handle, name)


def stall_first_write(marker: Path, stall_after: int = STALL_AFTER) -> None:
    """Makes this process's first checkpoint write stall after ``stall_after`` bytes (see :class:`StallingFile`)."""
    original = checkpoint.open_atomic
    state = {"first": True}

    @contextlib.contextmanager
    def open_atomic(path, mode="wb"):
        with original(path, mode) as handle:
            first, state["first"] = state["first"], False
            yield StallingFile(handle, marker, stall_after) if first else handle

    checkpoint.open_atomic = open_atomic


if __name__ == "__main__":
    stall_first_write(Path(sys.argv[1]))
    sys.exit(main(sys.argv[2:]))
