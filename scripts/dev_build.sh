#!/usr/bin/env bash
# Source-tree build for development: compiles the native modules into python/asanet/ so that
# `PYTHONPATH=python python -m pytest` runs against the working tree without reinstalling.
#   bash scripts/dev_build.sh [TARGET ...]     (targets: _C, _geometry; default: all)
# ASANET_BUILD_DIR picks the CMake build folder (default build/dev), so that several builds
# can run side by side.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
python="${PYTHON:-$root/.venv/bin/python}"
build_dir="${ASANET_BUILD_DIR:-$root/build/dev}"
cmake -S "$root" -B "$build_dir" -DASANET_INPLACE=ON -DCMAKE_BUILD_TYPE=Release \
  -DPython_EXECUTABLE="$python" >/dev/null
if [ "$#" -eq 0 ]; then
  cmake --build "$build_dir" -j 2
else
  for target in "$@"; do cmake --build "$build_dir" -j 2 --target "$target"; done
fi
