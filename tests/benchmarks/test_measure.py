"""benchmarks/measure.py: the CPU and ISA printed beside every ratio follow the environment."""

import os
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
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
