"""Inputs the command line refused only with a traceback, or not at all (issue 18): each is
one line naming the option, the file or the scheme, with exit code 2."""

from __future__ import annotations

import pytest

from reverb_twin.cli import RUN_SEED, main

TOO_LARGE = [2**63, 2**64, 2**200]


def _refused(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(list(argv))
    assert exit_.value.code == 2
    return capsys.readouterr().err.splitlines()[-1]


@pytest.mark.parametrize("seed", TOO_LARGE)
@pytest.mark.parametrize(
    ("command", "option"),
    [
        (["evaluate", "--scheme", "error", "--policy", "heuristic"], "--seed"),
        (["reproduce", "--heuristic", "--schemes", "error"], "--seed"),
        (["train", "--scheme", "error"], "--eval-seed"),
    ],
)
def test_a_run_seed_past_int64_is_refused_with_the_allowed_range(capsys, command, option, seed):
    line = _refused(capsys, *command, option, str(seed))
    assert f"{option} = " in line and "is out of range: allowed [0, 9223372036854775807]" in line
    assert "int64" in line


def test_the_largest_run_seed_runs(capsys, tmp_path):
    argv = ["evaluate", "--scheme", "error", "--policy", "heuristic", "--episodes", "1"]
    assert main([*argv, "--quiet", "--seed", str(int(RUN_SEED.high))]) == 0
