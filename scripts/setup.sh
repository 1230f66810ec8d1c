#!/usr/bin/env bash
# Sets up a fresh machine for asanet: Eigen from Debian, a virtual environment in .venv with the
# CPU build of torch 2.13.0 installed first (so pip never resolves another torch), then the
# package itself built against that torch. Safe to run again: each step is skipped when done.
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
"${pip[@]}" install numpy opencv-python-headless "pybind11>=2.12" "scikit-build-core>=0.10" "pytest>=7"
echo "[setup] building and installing asanet"
"${pip[@]}" install --no-build-isolation --no-deps .
