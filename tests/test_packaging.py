"""Packaging: the version, ``python -m reverb_twin``, py.typed, and a wheel whose dependencies
hold torch only in the train extra, leaving the choice of its build to the user (the CPU pin
lives only in constraints.txt)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

import reverb_twin

ROOT = Path(__file__).resolve().parents[1]


def test_version_is_the_packages_single_source():
    assert re.fullmatch(r"\d+\.\d+\.\d+(\.dev\d+)?", reverb_twin.__version__)
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" in project["dynamic"] and project["license"] == "MIT"
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert "Value-Based Reinforcement Learning" in (ROOT / "CITATION.cff").read_text()


@pytest.mark.slow
def test_python_dash_m_runs_the_cli():
    done = subprocess.run(
        [sys.executable, "-m", "reverb_twin", "--help"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0 and "reverb-twin" in done.stdout


def test_the_package_is_typed():
    assert (Path(reverb_twin.__file__).parent / "py.typed").is_file()


@pytest.mark.slow
def test_the_wheel_needs_torch_only_to_train_and_does_not_pin_it(tmp_path):
    # Built from a copy: setuptools writes build/ and an egg-info beside the sources it builds.
    source = tmp_path / "source"
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
    shutil.copytree(ROOT / "src", source / "src", ignore=ignore)
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, source)
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(source)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if done.returncode != 0:  # building needs setuptools from the registry
        pytest.skip(f"could not build the wheel here: {done.stderr.strip()[-200:]}")
    (wheel,) = tmp_path.glob("reverb_twin-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        (name,) = [n for n in archive.namelist() if n.endswith(".dist-info/METADATA")]
        metadata = archive.read(name).decode()
        assert any(n.endswith("reverb_twin/py.typed") for n in archive.namelist())
    heavy = ("Requires-Dist: torch", "Requires-Dist: stable-baselines3")
    requires = [line for line in metadata.splitlines() if line.startswith(heavy)]
    assert requires == [
        'Requires-Dist: stable-baselines3>=2.4; extra == "train"',
        'Requires-Dist: torch>=2.4; extra == "train"',
    ], requires
    assert f"Version: {reverb_twin.__version__}" in metadata
