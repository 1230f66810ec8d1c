"""benchmarks/measure.py: the CPU and ISA printed beside every ratio follow the environment; peak
memory is measured in alternation."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
import measure  # noqa: E402


def test_machine_description_names_the_aten_capability_and_the_onednn_isa():
    machine = measure.machine_description()
    assert machine["aten_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert machine["threads"] == torch.get_num_threads()
    assert machine["cpu"] and machine["onednn_isa"] != ""
    line = measure.machine_line(machine)
    assert machine["cpu"] in line and machine["aten_cpu_capability"] in line and machine["onednn_isa"] in line


@pytest.mark.skipif(not torch.backends.mkldnn.is_available() or os.uname().machine != "x86_64",
                    reason="oneDNN's x86 ISA cap")
def test_onednn_isa_follows_its_cap(monkeypatch):
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "SSE41")
    assert measure.onednn_isa() == "Intel SSE4.1"
    assert "ONEDNN_MAX_CPU_ISA=SSE41" in measure.machine_line(measure.machine_description())


def test_peak_memory_is_measured_in_alternation_and_reduced_by_median(monkeypatch):
    calls = []
    # A drift that falls with every measurement, whichever function it measures.
    drift = iter([50, 40, 30, 20, 10, 5])

    def fake_peak(function):
        calls.append(function())
        return 100 * (function() == "b") + next(drift)

    monkeypatch.setattr(measure, "peak_memory_bytes", fake_peak)
    peaks = measure.interleaved_median_peak_bytes({"a": lambda: "a", "b": lambda: "b"}, repeats=3)
    assert calls == ["a", "b", "a", "b", "a", "b"]
    assert peaks == {"a": 30, "b": 120}  # medians of (50, 30, 10) and 100 + (40, 20, 5)


def test_peak_memory_is_none_where_it_cannot_be_read(monkeypatch):
    monkeypatch.setattr(measure, "peak_memory_bytes", lambda function: None)
    assert measure.interleaved_median_peak_bytes({"a": lambda: 0}, repeats=2) == {"a": None}


_PEAKS_OF_A_FRESH_PROCESS = """
import sys, torch
sys.path.insert(0, sys.argv[1])
import measure
measure.enable_memory_measurement()
mib = 2 ** 20

def one_after_another():  # tensors of 1, 2, ..., 8 MiB, never two at a time
    for size in range(1, 9):
        block = torch.ones(size * mib // 4)
        del block

def all_at_once():
    return [torch.ones(size * mib // 4) for size in range(1, 9)]

for function in (one_after_another, all_at_once):
    function()
    peak = measure.peak_memory_bytes(function)
    print(-1 if peak is None else round(peak / mib))
"""


def test_peak_memory_is_the_most_a_call_holds_at_once():
    """With the measurement enabled from the first tensor on, blocks freed during the call leave
    the resident set: tensors of 1 to 8 MiB held one after another peak at 8 MiB, not at their
    sum (36 MiB, which is what they hold all at once). On a heap that had served and kept large
    blocks before, glibc serves them from its free blocks, which stay resident when freed."""
    result = subprocess.run([sys.executable, "-c", _PEAKS_OF_A_FRESH_PROCESS, str(BENCHMARKS)],
                            capture_output=True, text=True, timeout=120, check=True)
    one_after_another, all_at_once = (int(line) for line in result.stdout.split())
    if one_after_another < 0:
        pytest.skip("the resident-set high-water mark cannot be reset here (/proc/self/clear_refs)")
    assert 7 <= one_after_another <= 10
    assert 35 <= all_at_once <= 39
