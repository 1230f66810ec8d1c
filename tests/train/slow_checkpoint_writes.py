"""``asanet train ARGS`` with the first checkpoint write of the run stalled half-way (for test_faults.py).

    python slow_checkpoint_writes.py MARKER train ARGS...

Once the first checkpoint of this run has streamed ``STALL_AFTER`` bytes into its temporary
file, ``MARKER`` is written and the write stalls, so that the
test can SIGKILL the process while the checkpoint is half written. Later writes are not slowed.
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
    """Forwards to a file; after ``STALL_AFTER`` bytes marks ``marker`` and sleeps in ``write``."""

    def __init__(self, handle, marker: Path) -> None:
        self._handle, self._marker, self._written = handle, marker, 0

    def write(self, data) -> int:
        self._written += len(data)
        if self._written > STALL_AFTER:
            self._marker.write_text(f"{self._written} bytes written\n")
            time.sleep(600)
        return self._handle.write(data)

    def __getattr__(self, name):
        return getattr(self._handle, name)


def stall_first_write(marker: Path) -> None:
    original = checkpoint.open_atomic
    state = {"first": True}

    @contextlib.contextmanager
    def open_atomic(path, mode="wb"):
        with original(path, mode) as handle:
            first, state["first"] = state["first"], False
            yield StallingFile(handle, marker) if first else handle

    checkpoint.open_atomic = open_atomic


if __name__ == "__main__":
    stall_first_write(Path(sys.argv[1]))
    sys.exit(main(sys.argv[2:]))
