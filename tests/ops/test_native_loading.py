"""The native module refuses, with a clear message, a torch other than the one it was built against."""

import importlib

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
