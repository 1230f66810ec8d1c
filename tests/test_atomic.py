"""asanet._atomic: atomic writes, JSON without NaN, no leftovers, ordinary permissions."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from asanet import _atomic
from asanet._atomic import json_safe, write_bytes_atomic, write_json_atomic, write_text_atomic


def test_text_and_bytes_replace_the_file_and_leave_no_temporary(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old content\n")
    write_text_atomic(target, "nouveau contenu é\n")
    assert target.read_text(encoding="utf-8") == "nouveau contenu é\n"
    write_bytes_atomic(str(target), b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert sorted(path.name for path in tmp_path.iterdir()) == ["out.txt"]


def test_permissions_follow_the_umask_not_mkstemp(tmp_path):
    previous = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "shared.txt", "x")
    finally:
        os.umask(previous)
    assert (tmp_path / "shared.txt").stat().st_mode & 0o777 == 0o644


def test_failed_write_keeps_the_old_file_and_removes_the_temporary(tmp_path, monkeypatch):
    target = tmp_path / "keep.txt"
    target.write_text("old")

    def failing_replace(source, destination):
        raise OSError("disk full")

    monkeypatch.setattr(_atomic.os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        write_text_atomic(target, "new")
    assert target.read_text() == "old"
    assert sorted(path.name for path in tmp_path.iterdir()) == ["keep.txt"]


def test_missing_folder_raises(tmp_path):
    with pytest.raises(FileNotFoundError):
        write_text_atomic(tmp_path / "missing" / "out.txt", "x")


def test_json_writes_non_finite_floats_as_null(tmp_path):
    data = {"t_err": math.nan, "per_length": {100: {"r_err": math.inf}}, "pair": (1.5, -math.inf), "n": 3}
    write_json_atomic(tmp_path / "metrics.json", data)
    text = (tmp_path / "metrics.json").read_text()
    assert text.endswith("}\n") and "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"t_err": None, "per_length": {"100": {"r_err": None}}, "pair": [1.5, None], "n": 3}
    assert json_safe([math.nan, 2.0]) == [None, 2.0]


def test_json_refuses_values_it_cannot_represent(tmp_path):
    with pytest.raises(TypeError):
        write_json_atomic(tmp_path / "bad.json", {"value": object()})
    assert not list(tmp_path.iterdir())


def test_module_imports_neither_torch_nor_cv2():
    source = Path(__file__).resolve().parents[1] / "python"
    probe = "import sys, asanet._atomic; print('torch' in sys.modules, 'cv2' in sys.modules)"
    result = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True,
        env={**os.environ, "PYTHONPATH": str(source)},
    )
    assert result.stdout.split() == ["False", "False"]


def test_png_and_npz_writers(tmp_path):
    import cv2
    import numpy as np

    from asanet._atomic import write_npz_atomic, write_png_atomic

    image = np.arange(24, dtype=np.uint16).reshape(2, 4, 3) * 1000
    write_png_atomic(tmp_path / "image.png", image)
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "image.png"), cv2.IMREAD_UNCHANGED), image)
    with pytest.raises(TypeError, match="image must be uint8 or uint16 for PNG"):
        write_png_atomic(tmp_path / "float.png", image.astype(np.float32))
    for compressed in (True, False):
        write_npz_atomic(tmp_path / "arrays.npz", compressed=compressed, depth=image[..., 0], size=np.array([4, 2]))
        with np.load(tmp_path / "arrays.npz") as stored:
            np.testing.assert_array_equal(stored["depth"], image[..., 0])
            np.testing.assert_array_equal(stored["size"], [4, 2])
    assert sorted(path.name for path in tmp_path.iterdir()) == ["arrays.npz", "image.png"]


def test_write_npy_atomic_round_trips(tmp_path):
    import numpy as np

    from asanet._atomic import write_npy_atomic

    array = np.arange(6, dtype=np.float32).reshape(2, 3)
    write_npy_atomic(tmp_path / "a.npy", array)
    loaded = np.load(tmp_path / "a.npy", allow_pickle=False)
    assert loaded.dtype == np.float32 and (loaded == array).all()
    assert [p.name for p in tmp_path.iterdir()] == ["a.npy"]
