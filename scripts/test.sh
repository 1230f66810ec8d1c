#!/usr/bin/env bash
# Sets up (scripts/setup.sh), then checks the tree against the installed package:
#   bash scripts/test.sh                  ruff, the whole test suite, the docstring examples, then the
#                                         tests whose results depend on the CPU's vector instructions
#                                         once more as each CPU below this one (AVX-512: as AVX2 and
#                                         as a generic x86-64; AVX2: as a generic one)
#   bash scripts/test.sh ARGS...          pytest ARGS only (e.g. tests/ops -k warp)
#   bash scripts/test.sh --isa CPU [...]  the same as a CPU of that kind: avx512, avx2 or default
#                                         (torch's and asanet's generic builds)
# Running as another CPU sets what torch reads at start-up: ATEN_CPU_CAPABILITY (torch's vectorised
# kernels and asanet's, csrc/ops/common/cpu_dispatch.h) and, for a smaller CPU than an AVX-512
# one, ONEDNN_MAX_CPU_ISA (oneDNN's convolutions): an AVX2 CPU's AVX2, a generic CPU's SSE4.1.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"

# Exports what makes torch and asanet run as CPU $1 (avx512, avx2 or default).
run_as() {
  case "$1" in
    avx512) ;;  # oneDNN keeps its own choice (with AMX or AVX-512 BF16 where the CPU has them)
    avx2) export ONEDNN_MAX_CPU_ISA=AVX2 ;;
    default) export ONEDNN_MAX_CPU_ISA=SSE41 ;;
    *) echo "[test] --isa takes avx512, avx2 or default, not '$1'" >&2; exit 2 ;;
  esac
  export ATEN_CPU_CAPABILITY="$1"
  # One Inductor cache folder per CPU: a run as a generic CPU that shared the folder with AVX2
  # runs once compiled a kernel of AVX2 vector code without AVX2's flags, and failed.
  TORCHINDUCTOR_CACHE_DIR="${TORCHINDUCTOR_CACHE_DIR:-${TMPDIR:-/tmp}/torchinductor_$(id -un)}-as-$1"
  export TORCHINDUCTOR_CACHE_DIR
}

if [ "${1:-}" = "--isa" ]; then
  [ "$#" -ge 2 ] || { echo "[test] --isa needs a CPU: avx512, avx2 or default" >&2; exit 2; }
  run_as "$2"
  shift 2
fi

bash "$root/scripts/setup.sh"
cd "$root"
# ATen's capability on this CPU, and the one asked for: a smaller one, never a larger one (torch
# takes ATEN_CPU_CAPABILITY=avx512 on faith, and an AVX2 CPU would stop at the first AVX-512 instruction).
native="$(env -u ATEN_CPU_CAPABILITY .venv/bin/python -c "import torch; print(torch.backends.cpu.get_cpu_capability().lower())")"
capability="${ATEN_CPU_CAPABILITY:-$native}"
case "$native:$capability" in
  "$capability:$capability" | *:default | avx512:avx2) ;;
  *) echo "[test] asked to run as $capability, but this CPU runs torch as $native at most" >&2; exit 2 ;;
esac
kernel_builds() {
  .venv/bin/python -c "import asanet.ops as ops; print(' '.join(f'{k}={v}' for k, v in sorted(ops.kernel_builds().items())))"
}
echo "[test] as CPU: ATen $capability, oneDNN ${ONEDNN_MAX_CPU_ISA:-(its own)}; asanet kernels: $(kernel_builds)"

if [ "$#" -gt 0 ]; then
  exec .venv/bin/python -m pytest -q "$@"
fi
# The CPUs below this one, as which the CPU-dependent tests run again at the end.
case "$capability" in
  avx512) lower=(avx2 default) ;;
  default) lower=() ;;
  *) lower=(default) ;;
esac
echo "[test] ruff check"
.venv/bin/ruff check .
echo "[test] tests"
# The reruns below run the reference tests as each smaller CPU: tests/ops/test_generic_kernels.py
# need not run them too.
ASANET_ISA_RERUNS="${lower[*]:-none}" .venv/bin/python -m pytest -q
echo "[test] docstring examples"
# --pyargs: the examples of the installed package, the one the tests ran against.
.venv/bin/python -m pytest -q --doctest-modules --pyargs asanet

# The tests whose results depend on the vector instructions (pyproject.toml's markers): the
# kernels against their references, and those marked isa (the networks' convolutions, the
# kernels' property tests).
for cpu in ${lower[@]+"${lower[@]}"}; do
  (
    run_as "$cpu"
    echo "[test] as CPU $cpu (ATEN_CPU_CAPABILITY=$ATEN_CPU_CAPABILITY ONEDNN_MAX_CPU_ISA=${ONEDNN_MAX_CPU_ISA:-}):" \
      "the tests marked reference or isa; asanet kernels: $(kernel_builds)"
    .venv/bin/python -m pytest -q -p no:cacheprovider tests/ops tests/networks tests/property -m "reference or isa" \
      --deselect tests/ops/test_generic_kernels.py::test_generic_kernels_match_the_references \
      --deselect tests/ops/test_generic_kernels.py::test_avx2_kernels_match_the_references
  )
done
