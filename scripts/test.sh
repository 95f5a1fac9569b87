#!/usr/bin/env bash
# Install reverb-twin with its test extra (which holds the train extra: SB3, and CPU torch
# pinned by constraints.txt) into .venv, lint, check the import layers, then run the fast tier
# of the tests: every test not marked `slow`, on all cores. Arguments go to pytest (`bash scripts/test.sh tests/core -n 0`); the slow
# tier is `.venv/bin/python -m pytest -m slow -n 2`, which .ci/run adds.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
# --no-compile: Python compiles what it imports, not all of torch up front (a minute here)
.venv/bin/pip install --quiet --no-compile -c constraints.txt -e ".[test]"
.venv/bin/ruff check src tests benchmarks examples
.venv/bin/ruff format --check src tests benchmarks examples
.venv/bin/lint-imports
status=0
.venv/bin/python -m pytest -q -m "not slow" -n auto "$@" || status=$?
if [ "$status" -eq 5 ] && [ "$#" -gt 0 ]; then  # 5: what the arguments chose is all slow
    echo "scripts/test.sh: no fast test among them; run: .venv/bin/python -m pytest -m slow $*"
    status=0
fi
exit "$status"
