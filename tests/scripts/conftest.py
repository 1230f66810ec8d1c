"""A copy of the project's skeleton in which scripts/setup.sh and scripts/test.sh run without building.

The stand-in ``.venv/bin/python`` logs ``pip`` commands instead of running them (an install of the
package marks it installed), answers the checks for torch and the tools at once (importing torch
each time would take seconds), logs each ``-m pytest`` run with the CPU settings it ran under
instead of running it (and fails it where ``ATEN_CPU_CAPABILITY`` is ``FAKE_PYTEST_FAILS_AS``,
``native`` when unset), answers torch's CPU capability as a CPU of ``FAKE_CPU`` (avx512, avx2 or
default) lowered by ``ATEN_CPU_CAPABILITY`` would, and runs every other command on this
interpreter.
"""

import shutil
import stat
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FAKE_PYTHON = f"""\
#!/usr/bin/env bash
venv="$(cd "$(dirname "$0")/.." && pwd)"
if [ "$1" = "-m" ] && [ "$2" = "pip" ]; then
  shift 2
  echo "pip $*" | sed 's/ --disable-pip-version-check -q//' >> "$venv/pip.log"
  case "$*" in *"--no-deps ."*) touch "$venv/asanet-installed" ;; esac
  exit 0
fi
if [ "$1" = "-m" ] && [ "$2" = "pytest" ]; then
  shift 2
  echo "ATEN_CPU_CAPABILITY=${{ATEN_CPU_CAPABILITY:-}} ONEDNN_MAX_CPU_ISA=${{ONEDNN_MAX_CPU_ISA:-}}" \\
    "ASANET_ISA_RERUNS=${{ASANET_ISA_RERUNS:-}} pytest $*" >> "$venv/pytest.log"
  [ -z "${{TORCHINDUCTOR_CACHE_DIR:-}}" ] || echo "$TORCHINDUCTOR_CACHE_DIR" >> "$venv/inductor.log"
  [ "${{ATEN_CPU_CAPABILITY:-native}}" != "${{FAKE_PYTEST_FAILS_AS:-}}" ]; exit $?
fi
if [ "$1" = "-c" ] && [[ "$2" == *"get_cpu_capability"* ]]; then
  rank() {{ case "$1" in avx512) echo 2 ;; avx2) echo 1 ;; *) echo 0 ;; esac; }}
  cpu="${{FAKE_CPU:-avx2}}" asked="${{ATEN_CPU_CAPABILITY:-}}"
  if [ -n "$asked" ] && [ "$(rank "$asked")" -le "$(rank "$cpu")" ]; then cpu="$asked"; fi
  echo "$cpu"; exit 0
fi
if [ "$1" = "-c" ] && [[ "$2" == *"kernel_builds"* ]]; then
  echo "ssim=AS-ASKED"; exit 0
fi
if [ "$1" = "-c" ] && [[ "$2" == *"version('asanet')"* ]]; then
  [ -f "$venv/asanet-installed" ]; exit $?
fi
if [ "$1" = "-c" ] && [[ "$2" == "import torch, sys;"* || "$2" == "import numpy, cv2,"* ]]; then
  exit 0
fi
exec {sys.executable} "$@"
"""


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
    fake_python.write_text(FAKE_PYTHON)
    ruff = bin_folder / "ruff"
    ruff.write_text("#!/usr/bin/env bash\necho ruff 0.17.7\n")
    for executable in (fake_python, ruff):
        executable.chmod(executable.stat().st_mode | stat.S_IXUSR)
    return tmp_path
