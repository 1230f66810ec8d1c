"""scripts/demo.py: its report is valid JSON even when a summary is undefined (NaN)."""

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

DEMO = Path(__file__).resolve().parents[2] / "scripts" / "demo.py"


@pytest.fixture
def demo(monkeypatch):
    spec = importlib.util.spec_from_file_location("asanet_demo_script", DEMO)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_undefined_values_are_written_as_null(demo, monkeypatch, tmp_path):
    # A sequence without visible moving cars: the moving-pixel means are NaN.
    view_synthesis = {"static_rigid": 0.05, "moving_rigid": math.nan, "auto_mask_moving": math.nan}
    monkeypatch.setattr(demo, "generate", lambda data_dir, frames, size: None)
    monkeypatch.setattr(demo, "KittiOdometryDataset", lambda data_dir, size: None)
    monkeypatch.setattr(demo, "ground_truth_view_synthesis", lambda dataset: view_synthesis)
    monkeypatch.setattr(demo, "networks", lambda dataset: {"vo_latency_ms": 12.5})
    monkeypatch.setattr(demo, "odometry", lambda data_dir, out: {"t_err": None})
    monkeypatch.setattr(sys, "argv", ["demo.py", "--out", str(tmp_path)])
    assert demo.main() == 0
    text = (tmp_path / "demo.json").read_text()

    def refuse(constant):
        raise ValueError(f"{constant} in demo.json")

    report = json.loads(text, parse_constant=refuse)  # strict JSON: no NaN or Infinity
    assert report["view_synthesis"] == {"static_rigid": 0.05, "moving_rigid": None, "auto_mask_moving": None}
    assert report["networks"] == {"vo_latency_ms": 12.5} and report["odometry"] == {"t_err": None}


def test_size_must_suit_the_networks(demo, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["demo.py", "--size", "320x90"])
    with pytest.raises(SystemExit):
        demo.main()
    assert "multiples of 32 and at least 64" in capsys.readouterr().err
