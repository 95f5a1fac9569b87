#!/usr/bin/env bash
# Install reverb-twin into .venv (the base set: the shipped policies act in numpy, so no torch)
# and run the paper's reproduction. Extra arguments go to `reverb-twin reproduce`; one that
# trains (--train) needs the train extra: .venv/bin/pip install -c constraints.txt -e ".[train]".
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
# --no-compile: Python compiles what it imports, not every installed module up front
.venv/bin/pip install --quiet --no-compile -c constraints.txt -e .
.venv/bin/reverb-twin reproduce "$@"
