"""The native module refuses, with a clear message, a torch other than the one it was built against."""

import importlib
from pathlib import Path

import pytest
import torch

from asanet import _native


def test_build_matches_the_running_torch():
    build_info = importlib.import_module("asanet._build_info")
    assert build_info.TORCH_VERSION == torch.__version__
    native = importlib.import_module("asanet._C")
    assert native.TORCH_VERSION == torch.__version__
    assert hasattr(torch.ops.asanet, "inverse_warp")


def test_mismatched_torch_is_refused(monkeypatch):
    build_info = importlib.import_module("asanet._build_info")
    monkeypatch.setattr(build_info, "TORCH_VERSION", "1.0.0")
    with pytest.raises(ImportError, match=r"built against torch 1\.0\.0 but torch .* is installed"):
        _native.load_ops_library()


def test_missing_build_is_explained(monkeypatch):
    real_import = importlib.import_module

    def import_without_build_info(name, *args):
        if name == "asanet._build_info":
            raise ImportError("No module named 'asanet._build_info'")
        return real_import(name, *args)

    monkeypatch.setattr(importlib, "import_module", import_without_build_info)
    with pytest.raises(ImportError, match="native operators are not built.*pip install --no-build-isolation"):
        _native.load_ops_library()


def loads_under(monkeypatch, built_against: str, running: str) -> bool:
    """Whether load_ops_library accepts an extension built against one torch under another."""
    build_info = importlib.import_module("asanet._build_info")
    monkeypatch.setattr(build_info, "TORCH_VERSION", built_against)
    monkeypatch.setattr(torch, "__version__", running)
    try:
        _native.load_ops_library()
    except ImportError:
        return False
    return True


def test_another_build_of_the_same_release_is_accepted(monkeypatch):
    # 2.13.0+cpu and 2.13.0+cu126 share the C++ ABI the operators use.
    assert loads_under(monkeypatch, "2.13.0+cpu", "2.13.0+cu126")
    assert not loads_under(monkeypatch, "2.13.0+cpu", "2.13.1+cpu")


def test_pyproject_admits_exactly_the_torch_releases_the_extension_loads_under(monkeypatch):
    tomllib = pytest.importorskip("tomllib")
    from packaging.requirements import Requirement

    pyproject = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())
    (runtime,) = [Requirement(text) for text in pyproject["project"]["dependencies"] if text.startswith("torch")]
    (build,) = [Requirement(text) for text in pyproject["build-system"]["requires"] if text.startswith("torch")]
    (built_against,) = [specifier.version for specifier in build.specifier]
    candidates = ("2.13.0", "2.13.0+cpu", "2.13.0+cu126", "2.13.1", "2.13.0.post1", "2.14.0", "2.12.1", "2.13.0rc1")
    for candidate in candidates:
        allowed = runtime.specifier.contains(candidate, prereleases=True)
        assert allowed == loads_under(monkeypatch, built_against + "+cpu", candidate), candidate
