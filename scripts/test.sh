#!/usr/bin/env bash
# Sets up (scripts/setup.sh), then checks the tree against the installed package:
#   bash scripts/test.sh           ruff, the whole test suite, then the docstring examples
#   bash scripts/test.sh ARGS...   pytest ARGS only (e.g. tests/ops -k warp)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/setup.sh"
cd "$root"
if [ "$#" -gt 0 ]; then
  exec .venv/bin/python -m pytest -q "$@"
fi
echo "[test] ruff check"
.venv/bin/ruff check .
echo "[test] tests"
.venv/bin/python -m pytest -q
echo "[test] docstring examples"
# --pyargs: the examples of the installed package, the one the tests ran against.
exec .venv/bin/python -m pytest -q --doctest-modules --pyargs asanet
