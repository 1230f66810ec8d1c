#!/usr/bin/env bash
# Sets up a fresh machine for asanet: Eigen from Debian, a virtual environment in .venv with the
# CPU build of torch 2.13.0 installed first (so pip never resolves another torch), the build and
# test tools, then the package itself built against that torch. Safe to run again: each step is
# skipped when done, the package build too when none of its inputs (csrc/, python/asanet/,
# CMakeLists.txt, pyproject.toml, the torch and Python versions) changed since the last one.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"

if [ ! -f /usr/include/eigen3/Eigen/Core ]; then
  echo "[setup] installing libeigen3-dev"
  sudo_cmd=""
  [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  $sudo_cmd apt-get install -y -qq libeigen3-dev >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv"
  python3 -m venv .venv
fi
pip=(.venv/bin/python -m pip --disable-pip-version-check -q)
if ! .venv/bin/python -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '2.13.0')" 2>/dev/null; then
  echo "[setup] installing torch 2.13.0 (CPU)"
  "${pip[@]}" install torch==2.13.0
fi
# Run-time dependencies besides torch, build and test tools; ruff is pinned so that lint results do not change under a new release.
ruff_version="0.17.7"
if ! .venv/bin/python -c "import numpy, cv2, tqdm, yaml, pybind11, scikit_build_core, pytest, hypothesis" 2>/dev/null \
  || [ "$(.venv/bin/ruff --version 2>/dev/null)" != "ruff $ruff_version" ]; then
  echo "[setup] installing the build and test tools"
  "${pip[@]}" install numpy opencv-python-headless tqdm pyyaml "pybind11>=2.12" "scikit-build-core>=0.10" "pytest>=7" \
    hypothesis \
    "ruff==$ruff_version"
fi

# What the installed package is built from. Build outputs that scripts/dev_build.sh leaves in the
# source tree (modules, _build_info.py) and caches do not count.
package_inputs_hash() {
  {
    find csrc python/asanet -type f ! -path '*/__pycache__/*' ! -name '*.so' ! -name '*.pyc' \
      ! -name '_build_info.py' ! -name '.*.tmp' -print0 | LC_ALL=C sort -z | xargs -0 sha256sum
    sha256sum CMakeLists.txt pyproject.toml
    .venv/bin/python -c "import importlib.metadata as m, sys; print(m.version('torch'), sys.version)"
  } | sha256sum | cut -d ' ' -f 1
}
stamp=.venv/.asanet-build-inputs
inputs="$(package_inputs_hash)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$inputs" ] \
  && .venv/bin/python -c "import importlib.metadata as m; m.version('asanet')" 2>/dev/null; then
  echo "[setup] asanet is up to date (its sources did not change since it was built)"
else
  echo "[setup] building and installing asanet"
  rm -f "$stamp"
  "${pip[@]}" install --no-build-isolation --no-deps .
  echo "$inputs" >"$stamp"
fi
