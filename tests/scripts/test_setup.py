"""scripts/setup.sh skips the package build when none of its inputs changed since the last one.

setup.sh runs in a copy of the project's skeleton with a stand-in ``.venv/bin/python``: ``pip``
commands are logged instead of run (an install of the package marks it installed), the checks for
torch and the tools succeed at once (importing torch each time would take seconds), and every
other command runs on this interpreter, so the script's decisions are observed without building.
"""

import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BUILD = "pip install --no-build-isolation --no-deps ."


@pytest.fixture
def project(tmp_path):
    shutil.copytree(ROOT / "scripts", tmp_path / "scripts", ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "csrc" / "ops").mkdir(parents=True)
    (tmp_path / "csrc" / "ops" / "kernel.cpp").write_text("int kernel();\n")
    (tmp_path / "python" / "asanet").mkdir(parents=True)
    (tmp_path / "python" / "asanet" / "__init__.py").write_text('"""asanet."""\n')
    (tmp_path / "CMakeLists.txt").write_text("project(asanet)\n")
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "asanet"\n')
    bin_folder = tmp_path / ".venv" / "bin"
    bin_folder.mkdir(parents=True)
    fake_python = bin_folder / "python"
    fake_python.write_text(textwrap.dedent(f"""\
        #!/usr/bin/env bash
        venv="$(cd "$(dirname "$0")/.." && pwd)"
        if [ "$1" = "-m" ] && [ "$2" = "pip" ]; then
          shift 2
          echo "pip $*" | sed 's/ --disable-pip-version-check -q//' >> "$venv/pip.log"
          case "$*" in *"--no-deps ."*) touch "$venv/asanet-installed" ;; esac
          exit 0
        fi
        if [ "$1" = "-c" ] && [[ "$2" == *"version('asanet')"* ]]; then
          [ -f "$venv/asanet-installed" ]; exit $?
        fi
        if [ "$1" = "-c" ] && [[ "$2" == "import torch, sys;"* || "$2" == "import numpy, cv2,"* ]]; then
          exit 0
        fi
        exec {sys.executable} "$@"
        """))
    ruff = bin_folder / "ruff"
    ruff.write_text("#!/usr/bin/env bash\necho ruff 0.17.7\n")
    for executable in (fake_python, ruff):
        executable.chmod(executable.stat().st_mode | stat.S_IXUSR)
    return tmp_path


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
