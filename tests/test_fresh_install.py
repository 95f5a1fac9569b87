"""A fresh install without the train extra: no torch, and the paper's reproduction runs from
the shipped policies (acting in numpy); training is refused, naming the extra."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*argv: str | Path, timeout: int = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(a) for a in argv], capture_output=True, text=True, timeout=timeout, check=False
    )


@pytest.mark.slow
def test_the_base_install_reproduces_without_torch_and_refuses_to_train(tmp_path):
    started = time.perf_counter()
    # Installed from a copy: setuptools writes build/ and an egg-info beside the sources.
    source = tmp_path / "source"
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
    shutil.copytree(ROOT / "src", source / "src", ignore=ignore)
    for name in ("pyproject.toml", "README.md", "LICENSE", "constraints.txt"):
        shutil.copy2(ROOT / name, source)
    venv = tmp_path / "venv"
    assert _run(sys.executable, "-m", "venv", venv).returncode == 0
    bin_ = venv / "bin"
    pip = (bin_ / "pip", "install", "--quiet", "--no-compile", "-c", source / "constraints.txt")
    done = _run(*pip, source)
    if done.returncode != 0 and "No matching distribution" in done.stderr:
        pytest.skip(f"the base dependencies cannot be installed here: {done.stderr[-300:]}")
    assert done.returncode == 0, done.stderr[-2000:]
    installed = time.perf_counter()

    for heavy in ("torch", "stable_baselines3"):
        done = _run(bin_ / "python", "-c", f"import {heavy}")
        assert done.returncode != 0 and "ModuleNotFoundError" in done.stderr, heavy

    out = tmp_path / "results"
    done = _run(bin_ / "reverb-twin", "reproduce", "--runs", "20", "--out", out, "--quiet")
    assert done.returncode == 0, done.stderr[-2000:]
    assert (out / "report.md").is_file() and (out / "summary.json").is_file()
    reproduced = time.perf_counter()

    done = _run(bin_ / "reverb-twin", "train", "--scheme", "reverb", "--out", tmp_path / "p")
    assert done.returncode == 2
    assert "pip install 'reverb-twin[train]' -c constraints.txt" in done.stderr
    assert not (tmp_path / "p").exists()
    print(
        f"fresh install {installed - started:.1f} s, reproduce --runs 20 "
        f"{reproduced - installed:.1f} s"
    )
