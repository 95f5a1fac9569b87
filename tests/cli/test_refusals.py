"""Inputs the command line refused only with a traceback, or not at all (issue 18): each is
one line naming the option, the file or the scheme, with exit code 2."""

from __future__ import annotations

import pytest

from reverb_twin.cli import main
from reverb_twin.core.config.checks import SEED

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
    assert main([*argv, "--quiet", "--seed", str(int(SEED.high))]) == 0


def _failed(capsys, *argv: str) -> str:
    assert main(list(argv)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


def test_a_policy_for_a_scheme_not_run_is_refused_naming_it(capsys, tmp_path):
    policy = tmp_path / "reverb.zip"
    policy.write_bytes(b"never read")
    err = _failed(
        capsys, "reproduce", "--heuristic", "--schemes", "error", "--runs", "2",
        "--policy", f"reverb={policy}", "--out", str(tmp_path / "out"), "--quiet",
    )  # fmt: skip
    assert "--policy reverb=FILE: scheme 'reverb' is not run" in err
    assert "the schemes run: error" in err
    assert not (tmp_path / "out").exists()


def test_evaluate_with_a_folder_for_a_policy_says_it_is_a_folder(capsys, tmp_path):
    err = _failed(capsys, "evaluate", "--scheme", "error", "--policy", str(tmp_path), "--quiet")
    assert f"policy file '{tmp_path}' is a folder, not a policy file" in err
