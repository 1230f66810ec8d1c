#!/usr/bin/env bash
# Source-tree build for development: compiles the native modules and moves them into
# python/asanet/ so that `PYTHONPATH=python python -m pytest` runs against the working tree
# without reinstalling.
#   bash scripts/dev_build.sh [TARGET ...]     (targets: _C, _geometry; default: all)
# ASANET_BUILD_DIR picks the CMake build folder (default build/dev), so that several builds
# can run side by side. Each module is copied beside its destination, then renamed over it, so
# a process importing it meanwhile sees the old or the new file, never a partial one.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
python="${PYTHON:-$root/.venv/bin/python}"
build_dir="${ASANET_BUILD_DIR:-$root/build/dev}"
cmake -S "$root" -B "$build_dir" -DASANET_INPLACE=ON -DCMAKE_BUILD_TYPE=Release \
  -DPython_EXECUTABLE="$python" >/dev/null
targets=("$@")
[ "${#targets[@]}" -gt 0 ] || targets=(_C _geometry)
for target in "${targets[@]}"; do cmake --build "$build_dir" -j 2 --target "$target"; done
destination="$root/python/asanet"
install_atomically() {
  local built="$1" name
  name="$(basename "$built")"
  cp "$built" "$destination/.$name.tmp"
  mv -f "$destination/.$name.tmp" "$destination/$name"
}
for target in "${targets[@]}"; do
  for built in "$build_dir/inplace/$target".*.so; do install_atomically "$built"; done
done
install_atomically "$build_dir/inplace/_build_info.py"
