"""Every benchmark still runs: each benchmarks/*.py with --quick, as a subprocess.

The scripts are found by glob, so a new benchmark is covered without a change here. Each must
exit 0 and print at least one ratio line (a number followed by "x", e.g. "speed-up 1.7x"),
the figure its README row quotes.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import reverb_twin

BENCHMARKS = sorted((Path(__file__).parents[2] / "benchmarks").glob("*.py"))
RATIO = re.compile(r"\d[\d,]*(\.\d+)?\s?x\b")
QUICK_SECONDS = 600  # each runs in well under a minute alone; the slow tier shares the cores


def test_the_benchmarks_are_found() -> None:
    assert len(BENCHMARKS) >= 9, [b.name for b in BENCHMARKS]


@pytest.mark.slow
@pytest.mark.parametrize("script", BENCHMARKS, ids=lambda p: p.stem)
def test_benchmark_runs_quick_and_prints_its_ratios(script: Path, tmp_path: Path) -> None:
    # The package under test, wherever it lies (a worktree's src/ or the installed one).
    env = os.environ | {"PYTHONPATH": str(Path(reverb_twin.__file__).parents[1])}
    done = subprocess.run(
        [sys.executable, str(script), "--quick"],
        capture_output=True,
        text=True,
        timeout=QUICK_SECONDS,
        cwd=tmp_path,
        env=env,
        check=False,
    )
    assert done.returncode == 0, (
        f"{script.name} failed:\n{done.stdout[-3000:]}{done.stderr[-3000:]}"
    )
    ratios = [line for line in done.stdout.splitlines() if RATIO.search(line)]
    assert ratios, f"{script.name} printed no ratio line:\n{done.stdout[-3000:]}"
