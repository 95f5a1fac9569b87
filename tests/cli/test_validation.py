"""Validation in one place: a config field, a CLI option, a sweep spec's and a calibration
spec's entries are refused by the one checker (reverb_twin.core.config.checks) in the same
words, the field, the value and what is allowed, with exit code 2 on the command line; the
checks across domains are validate(config)'s."""

from __future__ import annotations

import pytest

from reverb_twin.agents.ppo import train
from reverb_twin.cli import main
from reverb_twin.core.config.checks import (
    COUNT,
    LEGACY_SEED,
    REAL,
    SEED,
    ConfigError,
    check_file,
    check_integer,
    check_names,
    check_number,
    reject_unknown,
)
from reverb_twin.core.loading import load_config
from reverb_twin.core.twin import DigitalTwin
from reverb_twin.core.validation import validate
from reverb_twin.simulation.backends import make_backend
from reverb_twin.simulation.montecarlo import check_runs
from reverb_twin.studies.calibration import load_calibration_spec
from reverb_twin.studies.specs import SpecError
from reverb_twin.studies.sweep import load_spec
from tiny_specs import CALIBRATION_SPEC

SWEEP = 'schemes = ["error"]\ncontroller = "heuristic"\nruns = 2\n'
SCHEMES = (
    "allowed reverb, perfect, cost, error, traditional, all, optimal, energy, reverb-eta-min, "
    "reverb-eta-max, reverb-eta-<value>"
)


def _spec(tmp_path, kind: str, top: str = "", old: str = "", new: str = ""):
    """A valid spec of ``kind`` ("sweep" or "calibrate"), with ``top`` as its first lines and
    ``old`` replaced by ``new``."""
    body = SWEEP if kind == "sweep" else CALIBRATION_SPEC
    path = tmp_path / f"{kind}.toml"
    path.write_text(top + body.replace(old, new), encoding="utf-8")
    return path


def _cli(capsys, *argv) -> tuple[int, str]:
    """The exit code and the last line on stderr (argparse prints its usage first)."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exit_:  # argparse's error: usage, then the message
        code = exit_.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err.strip().splitlines()[-1]


def _entry_points(tmp_path, kind: str, bad: dict[str, tuple]) -> list[tuple[list, str]]:
    """Per entry point, the command line that gives it ``bad[entry]``, and what its one-line
    refusal must say (a spec's names the spec file first)."""
    out = tmp_path / "out"
    calls = []
    for entry, (given, expected) in bad.items():
        if entry == "config":
            argv = ["config", "--set", given]
        elif entry == "cli":
            argv = given
        else:
            top, old, new = given
            spec = _spec(tmp_path, entry, top, old, new)
            argv = [entry, spec, "--out", out, "--quiet"]
            expected = f"{spec}: {expected}"
        calls.append((argv, expected))
    return calls


# Per kind of bad value: what each entry point is given, and the end of its one-line refusal.
BAD = {
    "out of range": {
        "config": (
            "twin.max_sensors=0",
            "twin.max_sensors (C) = 0 is out of range: allowed [1, inf)",
        ),
        "cli": (["reproduce", "--runs", "0"], "--runs = 0 is out of range: allowed [1, inf)"),
        "sweep": (("", "runs = 2", "runs = 0"), "runs = 0 is out of range: allowed [1, inf)"),
        "calibrate": (("", "runs = 2", "runs = 0"), "runs = 0 is out of range: allowed [1, inf)"),
    },
    "wrong type": {
        "config": (
            'twin.max_sensors="x"',
            "twin.max_sensors (C) must be an integer in [1, inf), got 'x'",
        ),
        "cli": (
            ["evaluate", "--scheme", "cost", "--episodes", "x"],
            "--episodes must be an integer in [1, inf), got 'x'",
        ),
        "sweep": (("", "runs = 2", "runs = 2.5"), "runs must be an integer in [1, inf), got 2.5"),
        "calibrate": (
            ("", "runs = 2", 'runs = "2"'),
            "runs must be an integer in [1, inf), got '2'",
        ),
    },
    "seed": {
        "config": (
            "network.layout_seed=-1",
            f"network.layout_seed = -1 is out of range: allowed {SEED}",
        ),
        "cli": (
            ["train", "--scheme", "cost", "--seed", "-1"],
            f"--seed = -1 is out of range: allowed {LEGACY_SEED}",
        ),
        "sweep": (
            ("seeds = [4294967296]\n", "", ""),
            f"seeds[0] = 4294967296 is out of range: allowed {LEGACY_SEED}",
        ),
        "calibrate": (
            ("sampler_seed = -1\n", "", ""),
            f"sampler_seed = -1 is out of range: allowed {LEGACY_SEED}",
        ),
    },
    "scheme name": {
        "config": (
            'ppo.select_schemes=["nope"]',
            f"ppo.select_schemes[0] = 'nope' is unknown: {SCHEMES}",
        ),
        "cli": (
            ["evaluate", "--scheme", "nope"],
            f"--scheme = 'nope' is unknown: {SCHEMES} (a scheme of your own: --import MODULE)",
        ),
        "sweep": (
            ("", '"error"', '"nope"'),
            f"schemes[0] = 'nope' is unknown: {SCHEMES} (a scheme of your own: name its module "
            "in imports)",
        ),
        "calibrate": (
            ("", 'scheme = "error"', 'scheme = "nope"'),
            f"targets[0].scheme = 'nope' is unknown: {SCHEMES}",
        ),
    },
    "unknown key": {
        "config": (
            "channel.outage_prob=0.1",
            "unknown field channel.outage_prob; did you mean 'outage_probability'? Allowed fields: "
            "bandwidth_hz, ",
        ),
        "sweep": (("rnus = 5\n", "", ""), "unknown key rnus; did you mean 'runs'? Allowed keys: "),
        "calibrate": (
            ("", "value = 2.0", "value = 2.0\nweigth = 1"),
            "unknown key targets[0].weigth; did you mean 'weight'? Allowed keys: scheme, metric, "
            "value, relative_to, weight",
        ),
    },
}


@pytest.mark.parametrize("kind", list(BAD))
def test_every_entry_point_refuses_a_bad_value_in_the_same_words_with_exit_2(
    tmp_path, capsys, kind
):
    for argv, expected in _entry_points(tmp_path, kind, BAD[kind]):
        code, line = _cli(capsys, *argv)
        assert code == 2, (argv, line)
        assert line.startswith("reverb-twin"), line
        assert expected in line, (argv, line)
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_every_entry_point_reads_toml_alike(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[twin\n", encoding="utf-8")
    for argv, what in (
        (["config", "--config", bad], "config file"),
        (["sweep", bad, "--out", tmp_path / "out"], "sweep spec"),
        (["calibrate", bad, "--out", tmp_path / "out"], "calibration spec"),
    ):
        code, line = _cli(capsys, *argv)
        assert code == 2 and f"error: {what} '{bad}' is not valid TOML: " in line, line
        missing = tmp_path / "missing.toml"
        code, line = _cli(capsys, *[missing if a == bad else a for a in argv])
        assert code == 2 and line.endswith(f"error: {what} '{missing}' does not exist"), line


def test_a_spec_error_is_a_config_error_naming_the_spec_file(tmp_path):
    for load, kind in ((load_spec, "sweep"), (load_calibration_spec, "calibrate")):
        path = _spec(tmp_path, kind, old="runs = 2", new="runs = -1")
        with pytest.raises(SpecError, match=rf"^{path}: runs = -1 is out of range") as caught:
            load(path)
        assert isinstance(caught.value, ConfigError)


def test_the_python_api_refuses_runs_workers_and_training_arguments_in_the_same_words():
    small_config = load_config()  # refused before any training
    with pytest.raises(ConfigError, match=r"^runs = 0 is out of range: allowed \[1, inf\)$"):
        check_runs(0)
    with pytest.raises(ConfigError, match=r"^workers = 0 is out of range: allowed \[1, inf\)$"):
        make_backend(workers=0)
    with pytest.raises(ConfigError, match=r"^seed = -1 is out of range: allowed \[0, 4294967295\]"):
        train("cost", small_config, seed=-1, progress=False)
    with pytest.raises(ConfigError, match=r"^total_timesteps must be an integer in \[1, inf\)"):
        train("cost", small_config, total_timesteps=2.5, progress=False)


def test_plant_bounds_are_validate_s_like_the_other_cross_domain_checks():
    outside = load_config().with_overrides({"twin.initial_mean": [1.0, 0.0]})  # sections pass
    message = (
        r"^twin\.initial_mean\[0\] = 1\.0 is out of range: allowed \[-1\.2, 0\.6\] "
        r"\(the state bounds of mountain_car\)$"
    )
    with pytest.raises(ConfigError, match=message):
        validate(outside)
    with pytest.raises(ConfigError, match=message):
        DigitalTwin(outside, "reverb")  # the twin validates what it is given
    with pytest.raises(ConfigError, match=message):
        load_config(overrides={"twin.initial_mean": [1.0, 0.0]})
    assert validate(load_config()) == load_config()


# --- the checker's own shapes ------------------------------------------------------------------
def test_a_wrong_type_names_the_range_unless_any_value_of_the_type_would_do():
    with pytest.raises(ConfigError, match=r"^n must be an integer in \[1, inf\), got 'x'$"):
        check_integer("n", "x", COUNT)
    with pytest.raises(ConfigError, match=r"^n must be an integer, got 1\.5$"):
        check_integer("n", 1.5, REAL)
    with pytest.raises(ConfigError, match=r"^x must be a number, got None$"):
        check_number("x", None)


def test_check_names_refuses_a_non_list_an_empty_name_an_empty_list_and_a_repeat():
    assert check_names("s", ["a", "b"]) == ("a", "b")
    assert check_names("s", []) == ()
    for value, message in (
        ("a", r"^s must be a list of names, got 'a'$"),
        (["a", ""], r"^s must be a list of names, got \['a', ''\]$"),
        ([], r"^s is empty: give at least one$"),
        (["a", "a"], r"^s names 'a' twice$"),
    ):
        with pytest.raises(ConfigError, match=message):
            check_names("s", value, empty=False)


def test_reject_unknown_keeps_a_list_s_order_sorts_a_set_and_names_a_top_level_key_alone():
    message = r"^unknown key rnus; did you mean 'runs'\? Allowed keys: schemes, runs$"
    with pytest.raises(ConfigError, match=message):
        reject_unknown("", {"rnus": 1}, ("schemes", "runs"), "key")
    with pytest.raises(ConfigError, match=r"^unknown field t\.z Allowed fields: a, b$"):
        reject_unknown("t", {"a": 1, "z": 2}, {"b", "a"})


def test_check_file_names_the_field_that_gave_the_path(tmp_path):
    path = tmp_path / "x.toml"
    path.touch()
    assert check_file(path, "config file", "base") == path
    with pytest.raises(
        ConfigError, match=r"^base\[1\]: config file '.*nope\.toml' does not exist$"
    ):
        check_file(tmp_path / "nope.toml", "config file", "base[1]")
    with pytest.raises(ConfigError, match=r"^policy file '.*' does not exist$"):
        check_file(tmp_path, "policy file")  # a folder is no file
