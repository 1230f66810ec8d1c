#!/usr/bin/env bash
# Sets up (scripts/setup.sh), then runs the main job (scripts/demo.py) on the built-in synthetic
# data. Extra arguments go to scripts/demo.py (--out, --frames, --size).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/setup.sh"
cd "$root"
exec .venv/bin/python scripts/demo.py "$@"
