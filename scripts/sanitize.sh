#!/usr/bin/env bash
# Memory safety of the native code: builds asanet._C and asanet._geometry with AddressSanitizer
# and UndefinedBehaviorSanitizer (CMake option ASANET_SANITIZE) into their own folder, then runs
# the operator tests (and the operator property tests) against that build.
#   bash scripts/sanitize.sh                 tests/ops (without test_compile.py) + tests/property/test_ops_properties.py
#   bash scripts/sanitize.sh PYTEST_ARGS...  pytest PYTEST_ARGS under the sanitizers instead
# PYTHON picks the interpreter (default .venv/bin/python); ASANET_SANITIZE_DIR the build folder
# (default build/sanitize). The source tree is not touched: the package is copied to
# $ASANET_SANITIZE_DIR/python with the sanitized modules beside it.
#
# Python itself is not instrumented, so libasan (and libstdc++) are preloaded; leak detection is off (CPython
# and torch keep their allocations until exit, which LeakSanitizer would report). Any ASan or
# UBSan report aborts the run with a non-zero exit status (halt_on_error=1).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
python="${PYTHON:-$root/.venv/bin/python}"
build_dir="${ASANET_SANITIZE_DIR:-$root/build/sanitize}"
compiler="${CXX:-c++}"  # CMake's default compiler unless CXX says otherwise (GCC or Clang)

echo "[sanitize] building with -fsanitize=address,undefined,float-cast-overflow in $build_dir"
cmake -S "$root" -B "$build_dir" -DASANET_INPLACE=ON -DASANET_SANITIZE=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DPython_EXECUTABLE="$python" >/dev/null
cmake --build "$build_dir" -j "${ASANET_BUILD_JOBS:-2}" --target _C _geometry

package="$build_dir/python"
rm -rf "$package"
mkdir -p "$package"
cp -r "$root/python/asanet" "$package/asanet"
find "$package/asanet" \( -name '*.so' -o -name '__pycache__' \) -prune -exec rm -rf {} +
cp "$build_dir"/inplace/_C.*.so "$build_dir"/inplace/_geometry.*.so "$build_dir/inplace/_build_info.py" \
  "$package/asanet/"

libasan="$("$compiler" -print-file-name=libasan.so)"
# libstdc++ too: ASan resolves the real __cxa_throw when it starts, and python is not a C++
# program, so without it the first C++ exception (any torch error) aborts in ASan's interceptor.
libstdcxx="$("$compiler" -print-file-name=libstdc++.so)"
for library in "$libasan" "$libstdcxx"; do
  if [ ! -e "$library" ]; then
    echo "[sanitize] cannot find $(basename "$library") for $compiler" >&2
    exit 1
  fi
done
if [ "$#" -eq 0 ]; then
  set -- "$root/tests/ops" "$root/tests/property/test_ops_properties.py" \
    --ignore="$root/tests/ops/test_compile.py"
fi
cd "$root"
echo "[sanitize] pytest $* (LD_PRELOAD=$libasan $libstdcxx)"
LD_PRELOAD="$libasan $libstdcxx" \
ASAN_OPTIONS="detect_leaks=0:halt_on_error=1:abort_on_error=1:detect_stack_use_after_return=1:strict_init_order=1" \
UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1" \
PYTHONPATH="$package" \
"$python" -m pytest -q -p no:cacheprovider "$@"
