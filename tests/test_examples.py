"""The example gallery: every script in examples/ is a sphinx-gallery item that runs.

Fast: each script parses and has the gallery's form (a module docstring whose first line is a
reST title underlined with ``=``, then ``# %%`` text cells), checks its key result with an
``assert``, and the gallery has its README.rst. Slow: each runs as a fresh process, as
``python examples/x.py``, within 120 s, exits 0 and writes nothing into examples/.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
TIMEOUT_S = 120


def _title(docstring: str) -> tuple[str, str]:
    """The first two non-blank lines of a docstring: the title and its underline."""
    lines = [line.rstrip() for line in docstring.strip().splitlines()]
    return (lines[0], lines[1]) if len(lines) > 1 else (lines[0], "")


def test_the_gallery_has_scripts_and_a_readme():
    assert len(SCRIPTS) >= 10, [p.name for p in SCRIPTS]
    title, underline = _title((EXAMPLES / "README.rst").read_text())
    assert underline and set(underline) == {"="} and len(underline) >= len(title)


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_each_script_is_a_gallery_item(script):
    source = script.read_text()
    module = ast.parse(source, filename=str(script))
    docstring = ast.get_docstring(module, clean=False)
    assert docstring, f"{script.name}: no module docstring"
    title, underline = _title(docstring)
    assert set(underline) == {"="} and len(underline) >= len(title), (
        f"{script.name}: the docstring's first line must be a title underlined with '='"
    )
    assert "\n# %%\n" in source, f"{script.name}: no '# %%' text cell"
    asserts = [node for node in ast.walk(module) if isinstance(node, ast.Assert)]
    assert asserts, f"{script.name}: no assert checks its key result"
    assert "__file__" not in source, f"{script.name}: sphinx-gallery gives no __file__"


def _listing() -> set[Path]:
    return {p for p in EXAMPLES.rglob("*") if "__pycache__" not in p.parts}


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_each_script_runs(script, tmp_path):
    before = _listing()
    env = {**os.environ, "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        cwd=tmp_path,
        env=env,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert _listing() == before, f"{script.name} wrote into examples/"
