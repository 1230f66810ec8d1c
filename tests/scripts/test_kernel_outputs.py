"""scripts/kernel_outputs.py: a record compares equal to a fresh run of the same kernels, one value
changed by one unit in the last place is found and named, and a record made as another CPU
capability is refused."""

import importlib.util
from pathlib import Path

import pytest
import torch

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "kernel_outputs.py"


@pytest.fixture(scope="module")
def kernel_outputs():
    spec = importlib.util.spec_from_file_location("kernel_outputs", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def record(kernel_outputs, tmp_path_factory):
    path = tmp_path_factory.mktemp("record") / "kernels.pt"
    assert kernel_outputs.main(["record", str(path)]) == 0
    return path


def test_a_run_of_the_same_kernels_is_bitwise_as_recorded(kernel_outputs, record, capsys):
    assert kernel_outputs.main(["compare", str(record)]) == 0
    assert "all bitwise as recorded" in capsys.readouterr().out


def test_one_ulp_is_a_difference_named_by_its_case(kernel_outputs, record, tmp_path, capsys):
    payload = torch.load(record)
    name = next(name for name in payload["results"] if name.startswith("inverse_warp torch.float32 per-pixel"))
    depth_gradient = payload["results"][name][-2]
    depth_gradient.view(-1)[5] = torch.nextafter(depth_gradient.view(-1)[5], torch.tensor(float("inf")))
    changed = tmp_path / "changed.pt"
    torch.save(payload, changed)
    assert kernel_outputs.main(["compare", str(changed)]) == 1
    out = capsys.readouterr().out
    assert f"differs: {name}, tensor {len(payload['results'][name]) - 2}" in out
    assert "1 tensors differ" in out


def test_a_record_of_another_capability_is_refused(kernel_outputs, record, tmp_path, capsys):
    payload = torch.load(record)
    payload["capability"] = "ANOTHER"
    other = tmp_path / "other.pt"
    torch.save(payload, other)
    assert kernel_outputs.main(["compare", str(other)]) == 2
    assert "recorded as CPU capability ANOTHER" in capsys.readouterr().err


def test_nan_matches_nan_bit_for_bit_and_signed_zeros_differ(kernel_outputs):
    nan = torch.tensor([float("nan"), 1.0])
    assert kernel_outputs.bitwise_equal(nan, nan.clone())
    assert not kernel_outputs.bitwise_equal(torch.tensor([0.0]), torch.tensor([-0.0]))
    assert not kernel_outputs.bitwise_equal(torch.zeros(2), torch.zeros(2, dtype=torch.float64))
