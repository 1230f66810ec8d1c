#!/usr/bin/env bash
# Sets up (scripts/setup.sh), then runs the main job, `asanet demo`, on the built-in synthetic
# data: generation, three-phase training (about 10 minutes on 2 cores), evaluation, report.
# Extra arguments go to `asanet demo` (e.g. --out DIR, --baseline, --minutes M).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/setup.sh"
cd "$root"
exec .venv/bin/asanet demo "$@"
