"""asanet.data loads torch and the Eigen module only when a part that needs them is used."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import asanet

# The folder holding the asanet package under test (the source tree or site-packages), so the
# subprocess imports the same build as this process.
PACKAGE_PARENT = Path(asanet.__file__).resolve().parents[1]


def loaded_after(statement: str, modules: list[str]) -> list[bool]:
    probe = f"import sys; {statement}; print(*[name in sys.modules for name in {modules!r}])"
    result = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True,
        env={**os.environ, "PYTHONPATH": str(PACKAGE_PARENT)},
    )
    return [word == "True" for word in result.stdout.split()]


@pytest.mark.parametrize(
    "statement, modules, expected",
    [
        # The generator's worker processes import only these.
        ("import asanet.data, asanet.data.synthetic", ["torch", "asanet._geometry"], [False, False]),
        # The geometry facade needs the Eigen module, not torch (its torch path loads on a tensor).
        ("import asanet.geometry", ["torch", "asanet._geometry"], [False, True]),
        # Datasets need torch, but the Eigen module only once a snippet has poses.
        ("import asanet.data.snippets", ["torch", "asanet._geometry"], [True, False]),
        ("from asanet.data.snippets import source_T_target_poses as f; import numpy as n; "
         "f(n.tile(n.eye(4), (3, 1, 1)))",
         ["asanet._geometry"], [True]),
    ],
)
def test_imports_are_lazy(statement, modules, expected):
    assert loaded_after(statement, modules) == expected
