"""Timing and peak-memory helpers shared by the benchmarks.

Peak memory on the CPU: torch keeps no CPU allocation statistics, so we read the process's
resident-set high-water mark. glibc is told to serve every allocation above 64 KiB with ``mmap``
(:func:`enable_memory_measurement`, fixed threshold), so that a freed tensor leaves the resident
set at once; before each measurement the mark is reset (``/proc/self/clear_refs``), and the peak
of one call is ``VmHWM - VmRSS`` measured around it: the most memory the call held at one time.
Measure before the timings, with the threshold fixed from the first tensor on: a heap that has
served large blocks keeps them, and allocations served from its free blocks stay resident when
freed, so a call's mark would add up blocks it never held together, by an amount that follows the
heap's history (docs/performance.md).
"""

from __future__ import annotations

import ctypes
import gc
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Optional

from asanet._atomic import write_json_atomic

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_libc = ctypes.CDLL("libc.so.6")
_memory_measurement_enabled = False


def use_steady_state_heap() -> None:
    """Keeps freed memory in glibc's heap instead of returning it to the system.

    By default glibc hands large freed blocks back to the kernel, depending on the history of
    allocations, and the next tensor of that size pays a page fault every 4 KiB (seen here: 20 ms
    for the 30 MB of one warp's outputs, on some runs and not others). A training loop
    allocates the same sizes every step; with this setting every run sees that steady state, for
    the native ops and the references alike, and timings measure computation.
    """
    _libc.mallopt(_M_MMAP_THRESHOLD, 32 * 1024 * 1024)  # glibc's largest threshold on 64-bit
    _libc.mallopt(_M_TRIM_THRESHOLD, 1 << 30)


def enable_memory_measurement() -> None:
    """Fixes glibc's mmap threshold at 64 KiB, until :func:`use_steady_state_heap`.

    Call it before the first large tensor and measure memory before the timings: every large
    tensor is then a fresh mapping, which changes allocation costs (see the module docstring).
    """
    global _memory_measurement_enabled
    _libc.mallopt(_M_MMAP_THRESHOLD, 64 * 1024)
    _memory_measurement_enabled = True


def _status_kib(field: str) -> int:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"{field} not in /proc/self/status")


def peak_memory_bytes(function: Callable[[], object]) -> Optional[int]:
    """Bytes of memory made resident by one call of ``function`` at its peak (None if unsupported).

    Call :func:`enable_memory_measurement` first (after the timings).
    """
    if not _memory_measurement_enabled:
        raise RuntimeError("call enable_memory_measurement() before peak_memory_bytes()")
    gc.collect()
    _libc.malloc_trim(0)
    try:
        with open("/proc/self/clear_refs", "w") as clear_refs:
            clear_refs.write("5")
    except OSError:
        return None
    before = _status_kib("VmRSS")
    result = function()
    peak = _status_kib("VmHWM")
    del result
    return max(0, peak - before) * 1024


def interleaved_median_peak_bytes(functions: dict, repeats: int = 5) -> dict:
    """:func:`peak_memory_bytes` of several functions measured in alternation (A, B, A, B, ...),
    as :func:`interleaved_median_seconds` times them; returns name -> median bytes over
    ``repeats`` calls (None if unsupported). One call's high-water mark varies with where the
    allocator happens to place the blocks.

    The high-water marks of the first calls after :func:`enable_memory_measurement` drift
    (docs/performance.md): measured one function after the other, the first would take more of
    that drift than the second, while in alternation both see the same allocator state.
    """
    peaks = {name: [] for name in functions}
    for _ in range(repeats):
        for name, function in functions.items():
            peaks[name].append(peak_memory_bytes(function))
    return {name: None if None in values else int(statistics.median(values)) for name, values in peaks.items()}


def interleaved_median_seconds(functions: dict, repeats: int, warmup: int = 1) -> dict:
    """Times several functions in alternation (A, B, A, B, ...), so that a change in the machine's
    load hits all of them alike; returns name -> min/median/max in seconds."""
    for _ in range(warmup):
        for function in functions.values():
            function()
    times = {name: [] for name in functions}
    for _ in range(repeats):
        for name, function in functions.items():
            start = time.perf_counter()
            function()
            times[name].append(time.perf_counter() - start)
    return {
        name: {"median_s": statistics.median(t), "min_s": min(t), "max_s": max(t), "repeats": repeats}
        for name, t in times.items()
    }


#: The checkout the benchmarks folder lies in (the default places of data beside it are relative to it).
SOURCE_ROOT = Path(__file__).resolve().parents[1]


def write_json_atomically(path: str, payload: dict) -> None:
    """:func:`asanet._atomic.write_json_atomic`, creating the folder of ``path`` first."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    write_json_atomic(path, payload)


#: Run in a child process with ``ONEDNN_VERBOSE=1``: one channels-last convolution, whose first
#: use makes oneDNN print the instruction set it dispatches to (``isa:...``).
_ONEDNN_PROBE = (
    "import torch\n"
    "x = torch.rand(1, 64, 32, 32).contiguous(memory_format=torch.channels_last)\n"
    "torch.nn.functional.conv2d(x, torch.rand(64, 64, 3, 3))\n"
)


def onednn_isa() -> str:
    """The instruction set oneDNN runs on here under this environment (e.g. ``Intel AVX2``),
    as oneDNN itself reports it, or ``"unknown"``."""
    environment = dict(os.environ, ONEDNN_VERBOSE="1")
    try:
        probe = subprocess.run([sys.executable, "-c", _ONEDNN_PROBE], env=environment, capture_output=True,
                               text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    found = re.search(r"onednn_verbose,(?:v1,)?info,cpu,isa:([^\n,]+)", probe.stdout + probe.stderr)
    return found.group(1).strip() if found else "unknown"


def cpu_model() -> str:
    """The CPU's model name with its family and model numbers, from ``/proc/cpuinfo``."""
    fields: dict = {}
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                key, _, value = line.partition(":")
                fields.setdefault(key.strip(), value.strip())
                if not line.strip():
                    break
    except OSError:
        return "unknown CPU"
    name = fields.get("model name", "unknown CPU")
    if "cpu family" in fields and "model" in fields:
        name += f" (family {fields['cpu family']}, model {fields['model']})"
    return name


def machine_description() -> dict:
    """What a ratio was measured on: CPU model, ATen's CPU capability and oneDNN's ISA (with the
    environment variables that cap them, as set), threads and logical CPUs."""
    import torch

    return {
        "cpu": cpu_model(),
        "aten_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "onednn_isa": onednn_isa(),
        "ATEN_CPU_CAPABILITY": os.environ.get("ATEN_CPU_CAPABILITY"),
        "ONEDNN_MAX_CPU_ISA": os.environ.get("ONEDNN_MAX_CPU_ISA"),
        "threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
    }


def machine_line(machine: dict) -> str:
    """:func:`machine_description` as one line to print beside the ratios."""
    caps = [f"{name}={machine[name]}" for name in ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA") if machine[name]]
    return (f"CPU {machine['cpu']}; ATen capability {machine['aten_cpu_capability']}, oneDNN ISA "
            f"{machine['onednn_isa']}" + (f" ({', '.join(caps)})" if caps else "")
            + f"; {machine['threads']} threads on {machine['cpu_count']} logical CPUs")
