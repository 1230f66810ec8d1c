"""scripts/setup.sh skips the package build when none of its inputs changed since the last one.

setup.sh runs in a copy of the project's skeleton with a stand-in ``.venv/bin/python``
(conftest.py, ``project``), so the script's decisions are observed without building.
"""

import os
import subprocess
from pathlib import Path

BUILD = "pip install --no-build-isolation --no-deps ."


def setup(project: Path) -> list[str]:
    """Runs setup.sh; returns the pip commands it issued."""
    log = project / ".venv" / "pip.log"
    log.unlink(missing_ok=True)
    environment = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
    subprocess.run(["bash", str(project / "scripts" / "setup.sh")], check=True, capture_output=True, text=True,
                   env=environment, timeout=120)
    return log.read_text().splitlines() if log.exists() else []


def test_second_run_skips_the_build_until_an_input_changes(project):
    assert BUILD in setup(project)
    assert setup(project) == []  # nothing changed: no build (and no tool install)
    # Build outputs of scripts/dev_build.sh and caches are not inputs.
    (project / "python" / "asanet" / "_C.cpython-311-x86_64-linux-gnu.so").write_bytes(b"\x7fELF")
    (project / "python" / "asanet" / "_build_info.py").write_text('TORCH_VERSION = "2.13.0+cpu"\n')
    (project / "python" / "asanet" / "__pycache__").mkdir()
    (project / "python" / "asanet" / "__pycache__" / "x.pyc").write_bytes(b"")
    assert setup(project) == []
    for changed in ("csrc/ops/kernel.cpp", "python/asanet/__init__.py", "CMakeLists.txt", "pyproject.toml"):
        with open(project / changed, "a") as handle:
            handle.write("# changed\n")
        assert setup(project) == [BUILD], changed
        assert setup(project) == [], changed
    (project / "python" / "asanet" / "new_module.py").write_text("")
    assert setup(project) == [BUILD]


def test_a_removed_package_or_a_failed_build_builds_again(project):
    assert BUILD in setup(project)
    (project / ".venv" / "asanet-installed").unlink()  # e.g. pip uninstall asanet
    assert setup(project) == [BUILD]
    (project / ".venv" / ".asanet-build-inputs").unlink()
    assert setup(project) == [BUILD]
