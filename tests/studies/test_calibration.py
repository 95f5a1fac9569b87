"""The calibration engine: a known optimum is found, workers and --resume share one study, a
search is reproducible, the sensitivity scan is the runs it says, and bad specs are refused.

Tiny runs throughout: the heuristic controller, 30-QI episodes and a few runs per trial."""

from __future__ import annotations

import json
import math
import os
import re
import textwrap
from pathlib import Path

import numpy as np
import optuna
import pytest

from reverb_twin.agents import EnergyPumpingController, load_policy, shipped_policy_path
from reverb_twin.agents.resolver import resolve_controller, source_named
from reverb_twin.agents.state_only import StateOnlyPolicy
from reverb_twin.agents.transport import PolicyBytes
from reverb_twin.cli import main
from reverb_twin.core.loading import load_config
from reverb_twin.results.tables import read_table
from reverb_twin.simulation.montecarlo import run_monte_carlo
from reverb_twin.studies.calibration import load_calibration_spec, run_calibration
from reverb_twin.studies.calibration.study import STUDY_NAME, open_storage

STEPS = {"plant.max_episode_steps": 30}
ROOT = Path(__file__).resolve().parents[2]
RUNS = 4
QUIET = {"progress": False, "log": lambda _: None, "workers": 1}  # in this process


def _spec(tmp_path, body: str, top: str = "", name: str = "spec.toml"):
    """A spec of the heuristic on 30-QI episodes, no sensitivity scan: ``top`` holds more
    top-level keys (TOML puts a key after a table header in that table), ``body`` the tables."""
    path = tmp_path / name
    head = f"""
        controller = "heuristic"
        runs = {RUNS}
        eval_seed = 7
    """
    if "sensitivity_points" not in top:
        top += "\nsensitivity_points = 0"
    text = textwrap.dedent(head) + top + '\n[set]\n"plant.max_episode_steps" = 30\n'
    path.write_text(text + textwrap.dedent(body), encoding="utf-8")
    return path


def _error_power(alpha: float) -> float:
    """The brute-force reference: Error-based's mean power over the spec's runs at alpha."""
    config = load_config(overrides={**STEPS, "channel.path_loss_exponent": alpha})
    controller = EnergyPumpingController("error", config)
    result = run_monte_carlo("error", controller, config, RUNS, seed=7, progress=False, record=())
    return float(result.columns["power_sum_w"].mean())


ALPHA = """
    [parameters."channel.path_loss_exponent"]
    low = 2.0
    high = 4.0
"""
ERROR_POWER = """
    [[targets]]
    scheme = "error"
    metric = "power_sum_w"
    value = 2.0
"""
TWO_TARGETS = """
    [parameters.network.noise_std_range.1.0]
    low = 0.001
    high = 0.005
    log = true
    [[targets]]
    scheme = "error"
    metric = "power_sum_w"
    value = 2.0
    [[targets]]
    scheme = "traditional"
    metric = "steps"
    value = 1.0
    relative_to = "perfect"
    weight = 0.5
"""


def _study(folder):
    return optuna.load_study(study_name=STUDY_NAME, storage=open_storage(folder))


@pytest.mark.slow
def test_a_known_optimum_is_recovered_at_least_as_well_as_a_brute_force_grid(tmp_path):
    true_alpha = 3.1
    target = _error_power(true_alpha)
    body = ALPHA + ERROR_POWER.replace("value = 2.0", f"value = {target!r}")
    spec = _spec(tmp_path, body, "trials = 12\nstartup_trials = 4")
    out = run_calibration(spec, tmp_path / "out", **QUIET)
    result = json.loads((out / "calibration.json").read_text())
    fitted = result["best"]["parameters"]["channel.path_loss_exponent"]
    grid = np.linspace(2.0, 4.0, 11)  # about as many runs as the search, spaced 0.2
    grid_loss = [math.log(_error_power(a) / target) ** 2 for a in grid]
    assert result["best"]["loss"] <= min(grid_loss)
    assert abs(fitted - true_alpha) < 0.1
    (entry,) = result["targets"]
    assert entry["paper"] == target
    assert entry["fitted"] == pytest.approx(_error_power(fitted), rel=1e-12)
    assert entry["residual"] == pytest.approx(math.log(entry["fitted"] / target), rel=1e-12)
    trials = read_table(out / "trials.parquet")
    assert len(trials["number"]) == 12 and result["best"]["loss"] == np.nanmin(trials["loss"])
    for name in ("history.png", "residuals.png", "report.md"):
        assert (out / name).stat().st_size > 0


@pytest.mark.slow
def test_the_same_seed_gives_the_same_search_and_the_loss_is_the_weighted_log_residuals(
    tmp_path,
):
    spec = _spec(tmp_path, ALPHA + TWO_TARGETS, "trials = 3\nstartup_trials = 2")
    tables = []
    for name in ("a", "b"):
        run_calibration(spec, tmp_path / name, **QUIET)
        tables.append(read_table(tmp_path / name / "trials.parquet"))
    for column, values in tables[0].items():
        if column != "seconds":  # the CPU time each trial took
            np.testing.assert_array_equal(values, tables[1][column], err_msg=column)
    a = tables[0]
    ratio = a["traditional.steps"] / a["perfect.steps"]
    np.testing.assert_array_equal(a["figure traditional/perfect steps"], ratio)
    expected = np.log(a["error.power_sum_w"] / 2.0) ** 2 + 0.5 * np.log(ratio) ** 2
    np.testing.assert_allclose(a["loss"], expected, rtol=1e-12)
    other = _spec(tmp_path, ALPHA + TWO_TARGETS, "trials = 3\nsampler_seed = 1", "other.toml")
    run_calibration(other, tmp_path / "c", **QUIET)
    changed = read_table(tmp_path / "c" / "trials.parquet")["channel.path_loss_exponent"]
    assert not np.array_equal(changed, a["channel.path_loss_exponent"])


@pytest.mark.slow
def test_resume_continues_to_the_requested_count_and_never_repeats_a_finished_trial(
    tmp_path, capsys
):
    spec = _spec(tmp_path, ALPHA + TWO_TARGETS, "trials = 2\nstartup_trials = 2")
    out = tmp_path / "out"
    assert main(["calibrate", str(spec), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    first = read_table(out / "trials.parquet")
    # Without --resume a folder of this spec's study is refused; --force would start afresh.
    assert (
        main(
            [
                "calibrate",
                str(spec),
                "--out",
                str(out),
                "--trials",
                "4",
                "--workers",
                "1",
                "--quiet",
            ]
        )
        == 2
    )
    assert "--resume" in capsys.readouterr().err
    # A trial asked by a killed calibration after its last seal: cut off on resume, not counted.
    _study(out).ask()
    args = [
        "calibrate",
        str(spec),
        "--out",
        str(out),
        "--trials",
        "4",
        "--resume",
        "--workers",
        "1",
    ]
    assert main(args) == 0
    assert "bytes after the last sealed trial cut off" in capsys.readouterr().out
    trials = _study(out).trials
    states = [t.state.name for t in trials]
    assert states == ["COMPLETE"] * 4
    after = read_table(out / "trials.parquet")
    for column in ("channel.path_loss_exponent", "network.noise_std_range.1.0", "loss"):
        np.testing.assert_array_equal(after[column][:2], first[column])
    done = [tuple(t.params.values()) for t in trials if t.state.name == "COMPLETE"]
    assert len(set(done)) == 4
    # Resuming a study that already holds the count runs no trial.
    assert main(args) == 0
    assert len(_study(out).trials) == 4


@pytest.mark.slow
def test_two_workers_share_one_study(tmp_path):
    spec = _spec(tmp_path, ALPHA + TWO_TARGETS, "trials = 4\nstartup_trials = 2")
    out = run_calibration(spec, tmp_path / "out", **{**QUIET, "workers": 2})
    trials = _study(out).trials
    assert [t.state.name for t in trials] == ["COMPLETE"] * 4
    pids = {pid for t in trials for pid in t.user_attrs["pids"]}
    assert len(pids) == 2 and os.getpid() not in pids
    assert json.loads((out / "calibration.json").read_text())["trials"]["complete"] == 4


@pytest.mark.slow
def test_a_refused_combination_fails_its_trial_with_the_reason_and_counts(tmp_path):
    body = """
        [parameters.network.noise_std_range.1.0]
        low = 0.001
        high = 0.02
        [parameters.network.noise_std_range.1.1]
        low = 0.0011
        high = 0.021
    """
    spec = _spec(tmp_path, body + ERROR_POWER, "trials = 4\nstartup_trials = 4")
    out = run_calibration(spec, tmp_path / "out", **QUIET)
    trials = read_table(out / "trials.parquet")
    failed = trials["state"] == "FAIL"
    assert failed.any() and not failed.all() and len(failed) == 4
    low, high = trials["network.noise_std_range.1.0"], trials["network.noise_std_range.1.1"]
    np.testing.assert_array_equal(failed, low > high)
    for error in trials["error"][failed]:
        assert "network.noise_std_range[1]" in error and "low <= high" in error


@pytest.mark.slow
def test_the_sensitivity_scan_and_elasticities_are_the_runs_they_say(tmp_path):
    spec = _spec(tmp_path, ALPHA + ERROR_POWER, "trials = 2\nsensitivity_points = 3")
    out = run_calibration(spec, tmp_path / "out", **QUIET)
    best = json.loads((out / "calibration.json").read_text())["best"]["parameters"]
    alpha = best["channel.path_loss_exponent"]
    table = read_table(out / "sensitivity.parquet")
    np.testing.assert_array_equal(table["kind"], ["scan"] * 3 + ["step"] * 2)
    steps = [alpha * math.exp(-0.05), alpha * math.exp(0.05)]
    np.testing.assert_allclose(table["value"], [2.0, 3.0, 4.0, *steps])
    reference = [_error_power(v) for v in table["value"]]
    np.testing.assert_allclose(table["figure"], reference, rtol=1e-12)
    (elasticity,) = read_table(out / "elasticities.parquet")["elasticity"]
    expected = math.log(reference[4] / reference[3]) / 0.1
    assert elasticity == pytest.approx(expected, rel=1e-9)
    assert elasticity > 0  # a higher path-loss exponent costs more power
    assert (out / "sensitivity.png").stat().st_size > 0
    assert "## Sensitivity" in (out / "report.md").read_text()


def make_controller(scheme, config, data):
    """The calibration's perfect-policy controller of ``scheme``, from the policy's bytes."""
    source = source_named("perfect-policy")
    return resolve_controller(source, scheme, config, PolicyBytes.of(data))


def test_the_perfect_policy_acts_on_each_scheme_s_state_and_refuses_reverb():
    config = load_config(overrides=STEPS)
    data = shipped_policy_path("perfect").read_bytes()
    policy = load_policy(shipped_policy_path("perfect"))
    for scheme in ("perfect", "error", "traditional"):
        controller = make_controller(scheme, config, data)
        assert isinstance(controller, StateOnlyPolicy) and controller.state_columns == 2
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 4)).astype(np.float32)
    error = make_controller("error", config, data)
    np.testing.assert_array_equal(error.act(obs), policy.act(obs[:, :2]))
    perfect = make_controller("perfect", config, data)
    np.testing.assert_array_equal(perfect.act(obs[:, :2]), policy.act(obs[:, :2]))
    # On Perfect itself the wrapper is the policy: the same episodes.
    own = run_monte_carlo("perfect", policy, config, 3, progress=False, record=())
    wrapped = run_monte_carlo(
        "perfect", make_controller("perfect", config, data), config, 3, progress=False, record=()
    )
    np.testing.assert_array_equal(own.columns["steps"], wrapped.columns["steps"])
    with pytest.raises(ValueError, match=r"cannot act for scheme 'reverb': its actions"):
        make_controller("reverb", config, data)


GOOD = ALPHA + ERROR_POWER


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s: "trails = 3\n" + s, r"unknown key trails; did you mean 'trials'"),
        (lambda s: s.replace("[set]", "[sett]"), r"unknown key sett; did you mean 'set'"),
        (
            lambda s: s.replace("high = 4.0", "high = 2.0"),
            r"parameters\.channel\.path_loss_exponent: low = 2\.0 must be below",
        ),
        (
            lambda s: s.replace("low = 2.0", "low = 0.5"),
            r"parameters at their low \(channel\.path_loss_exponent\): channel\.path_loss_exponent "
            r"= 0\.5 is out of range",
        ),
        (
            lambda s: s.replace("high = 4.0", "high = 4.0\nlog = 1"),
            r"parameters\.channel\.path_loss_exponent\.log must be a boolean \(true or false\), "
            r"got 1",
        ),
        (
            lambda s: s.replace("high = 4.0", "high = 4.0\nstep = 1"),
            r"unknown key parameters\.channel\.path_loss_exponent\.step",
        ),
        (
            lambda s: s.replace("path_loss_exponent", "path_loss"),
            r"parameters at their low \(channel\.path_loss\): unknown field channel\.path_loss; "
            r"did you mean 'path_loss_exponent'",
        ),
        (
            lambda s: s + '[parameters."network.noise_std_range.5.0"]\nlow = 0.1\nhigh = 0.2\n',
            r"parameters\.network\.noise_std_range\.5\.0: network\.noise_std_range\.5 is not an "
            r"element",
        ),
        (
            lambda s: s + '[parameters."network.noise_std_range.x"]\nlow = 0.1\nhigh = 0.2\n',
            r"parameters\.network\.noise_std_range\.x must name a field",
        ),
        (
            lambda s: s.replace('scheme = "error"', 'scheme = "reverb"'),
            r"targets\[0\]\.scheme = 'reverb': REVERB is never a calibration target",
        ),
        (
            lambda s: s.replace('scheme = "error"', 'scheme = "eror"'),
            r"targets\[0\]\.scheme = 'eror' is unknown",
        ),
        (
            lambda s: s.replace("power_sum_w", "power"),
            r"targets\[0\]\.metric = 'power' is unknown: allowed steps",
        ),
        (
            lambda s: s.replace("value = 2.0", "value = -2.0"),
            r"targets\[0\]\.value = -2\.0 is out of range: allowed \(0, inf\)",
        ),
        (
            lambda s: s.replace("value = 2.0", "value = 1" + "0" * 400),
            r"targets\[0\]\.value must be finite, got 10+",
        ),
        (
            lambda s: s.replace("value = 2.0", 'value = 2.0\nrelative_to = "error"'),
            r"targets\[0\]\.relative_to must name another scheme",
        ),
        (
            lambda s: s.replace("value = 2.0", "value = 2.0\nweight = 0"),
            r"targets\[0\]\.weight = 0 is out of range",
        ),
        (
            lambda s: s.replace("runs = 4", "runs = 0"),
            r"runs = 0 is out of range: allowed \[1, inf\)",
        ),
        (
            lambda s: s.replace('"heuristic"', '"trained"'),
            r"controller = 'trained' is unknown: allowed heuristic, perfect-policy",
        ),
        (
            lambda s: s.replace('"plant.max_episode_steps" = 30', '"plant.max_episode_steps" = 0'),
            r"base and \[set\]: plant\.max_episode_steps = 0 is out of range",
        ),
        (lambda s: s.split("[[targets]]")[0], r"targets must be a non-empty array of tables"),
    ],
)
def test_a_bad_spec_exits_2_naming_the_field(tmp_path, capsys, edit, message):
    good = _spec(tmp_path, GOOD)
    load_calibration_spec(good)  # the unedited spec is fine
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(good.read_text()))
    assert main(["calibrate", str(bad), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"reverb-twin: error: {bad}: ") and len(err.strip().splitlines()) == 1
    assert re.search(message, err), err
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_calibrate_without_optuna_says_what_to_install(monkeypatch, tmp_path, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "optuna" else real(name, *a)
    )
    code = main(["calibrate", str(tmp_path / "spec.toml"), "--out", str(tmp_path / "out")])
    assert code == 2
    assert "pip install 'reverb-twin[optuna]'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.parametrize("damage", [b"garbage\x00\x01", b'{"op_code": 0, "worker_', b"\n\n"])
def test_a_damaged_journal_is_refused_untouched_and_force_starts_afresh(tmp_path, capsys, damage):
    spec = _spec(tmp_path, ALPHA + TWO_TARGETS, "trials = 1\nstartup_trials = 1")
    out = tmp_path / "out"
    args = ["calibrate", str(spec), "--out", str(out), "--workers", "1", "--quiet"]
    assert main(args) == 0
    journal = out / "study.journal"
    journal.write_bytes(damage)
    assert main([*args, "--resume"]) == 2
    err = capsys.readouterr().err  # its seal in the manifest does not verify
    assert f"{journal} is cut or changed" in err and "--force" in err, err
    assert journal.read_bytes() == damage  # nothing appended to a log nobody can replay
    assert main([*args, "--force"]) == 0
    assert len(read_table(out / "trials.parquet")["loss"]) == 1


@pytest.mark.slow
def test_a_named_policy_file_is_the_controller_and_part_of_the_search(tmp_path, capsys):
    import shutil

    shutil.copy(shipped_policy_path("perfect"), tmp_path / "mine.zip")
    top = 'controller = "perfect-policy"\ntrials = 2\nstartup_trials = 2'
    shipped = _spec(tmp_path, ALPHA + ERROR_POWER, top, name="shipped.toml")
    named = _spec(tmp_path, ALPHA + ERROR_POWER, top + '\npolicy = "mine.zip"', name="named.toml")
    # _spec's head sets the heuristic: the later key must win, so strip it.
    for path in (shipped, named):
        path.write_text(path.read_text().replace('controller = "heuristic"\n', ""))
    runs = {}
    for spec in (shipped, named):
        out = tmp_path / spec.stem
        assert main(["calibrate", str(spec), "--out", str(out), "--workers", "1", "--quiet"]) == 0
        runs[spec.stem] = read_table(out / "trials.parquet")["loss"]
    np.testing.assert_array_equal(runs["shipped"], runs["named"])  # the same policy bytes
    record = json.loads((tmp_path / "named" / "calibration.json").read_text())
    assert record["spec"]["policy"].endswith("mine.zip") and record["spec"]["policy_sha256"]
    # Another Perfect policy under the same name is another search: --resume refuses it.
    shutil.copy(ROOT / "docs" / "calibration" / "perfect-policy-0.1.zip", tmp_path / "mine.zip")
    args = ["calibrate", str(named), "--out", str(tmp_path / "named"), "--quiet", "--resume"]
    capsys.readouterr()
    assert main(args) == 2
    assert "another spec" in capsys.readouterr().err
    # Another scheme's policy is refused before any work, naming the mismatch.
    shutil.copy(shipped_policy_path("traditional"), tmp_path / "mine.zip")
    assert main([*args[:-1], "--force"]) == 2
    assert "policy file was trained for scheme 'traditional'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ('policy = "missing.zip"', "policy: policy file .*missing.zip' does not exist"),
        ("policy = 3", "policy must be a policy file name"),
    ],
)
def test_a_bad_policy_entry_exits_2_naming_it(tmp_path, capsys, line, message):
    top = 'controller = "perfect-policy"\n' + line
    spec = _spec(tmp_path, ALPHA + ERROR_POWER, top)
    spec.write_text(spec.read_text().replace('controller = "heuristic"\n', ""))
    assert main(["calibrate", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert re.search(message, capsys.readouterr().err)
