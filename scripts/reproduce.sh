#!/usr/bin/env bash
# Install reverb-twin into .venv (CPU torch pinned by constraints.txt) and run the paper's
# reproduction. Extra arguments go to `reverb-twin reproduce`.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
# --no-compile: Python compiles what it imports, not all of torch up front (a minute here)
.venv/bin/pip install --quiet --no-compile -c constraints.txt -e .
.venv/bin/reverb-twin reproduce "$@"
