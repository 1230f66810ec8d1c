#!/usr/bin/env bash
# Sets up (scripts/setup.sh), then runs the whole test suite against the installed package.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/setup.sh"
cd "$root"
exec .venv/bin/python -m pytest -q "$@"
