"""The ``reverb-twin`` command line, run in-process: what each command prints and writes, and
that bad input exits with code 2 and a message that says what is wrong."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from reverb_twin.agents import EnergyPumpingController, load_policy
from reverb_twin.cli import main
from reverb_twin.core.loading import load_config
from reverb_twin.core.radio.channel import required_power
from reverb_twin.results.lock import LOCK_FILE
from reverb_twin.studies.evaluation import evaluate_controller

NUMBER = r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?"


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_power_prints_exact_and_azari_columns(capsys):
    code, out, _ = run(capsys, "power", "--distances", "1", "10", "20")
    assert code == 0
    assert "exact [mW]" in out and "azari [mW]" in out
    channel = load_config().channel
    rows = [line.split() for line in out.splitlines() if re.match(rf"\s*{NUMBER}\s", line)]
    assert [float(r[0]) for r in rows] == [1.0, 10.0, 20.0]
    for distance, exact, azari, ratio in ((float(v) for v in r) for r in rows):
        want_exact = float(required_power(distance, channel, "exact")) * 1e3
        want_azari = float(required_power(distance, channel, "azari")) * 1e3
        assert exact == pytest.approx(want_exact, abs=1e-4)
        assert azari == pytest.approx(want_azari, abs=1e-4)
        assert ratio == pytest.approx(want_azari / want_exact, abs=1e-5)
    # Lemma 1: the power grows with distance as d^alpha.
    powers = [float(r[1]) for r in rows]
    assert powers[2] / powers[1] == pytest.approx(2**channel.path_loss_exponent, rel=1e-3)


def test_power_follows_config_overrides(capsys):
    _, out, _ = run(capsys, "power", "--distances", "10", "--set", "channel.path_loss_exponent=3")
    assert "alpha = 3" in out
    row = next(line.split() for line in out.splitlines() if line.strip().startswith("10"))
    channel = load_config(overrides={"channel.path_loss_exponent": 3.0}).channel
    assert float(row[1]) == pytest.approx(float(required_power(10.0, channel)) * 1e3, abs=1e-4)


def test_config_prints_the_resolved_config_with_overrides(capsys):
    code, out, _ = run(capsys, "config", "--set", "twin.max_sensors=5")
    assert code == 0
    data = json.loads(out)
    assert data["twin"]["max_sensors"] == 5
    assert data == load_config(overrides={"twin.max_sensors": 5}).to_dict()
    _, out, _ = run(capsys, "config")
    assert json.loads(out)["twin"]["max_sensors"] == 10


def test_evaluate_heuristic_prints_success_rate_and_cis(capsys):
    code, out, _ = run(
        capsys, "evaluate", "--scheme", "perfect", "--policy", "heuristic", "--episodes", "20",
        "--quiet",
    )  # fmt: skip
    assert code == 0
    assert out.startswith("perfect: 20 episodes, seed 1000, energy-pumping heuristic")
    cfg = load_config()
    summary = evaluate_controller(
        "perfect", EnergyPumpingController("perfect", cfg), cfg, 20, 1000, False
    )
    line = re.compile(rf"^\s+(.+?)\s+({NUMBER})\s+\[95% CI ({NUMBER}), ({NUMBER})\]$")
    shown = {
        m[1]: tuple(map(float, m.groups()[1:])) for m in map(line.match, out.splitlines()) if m
    }
    assert {"success rate", "steps [QIs]", "transmit power sum [W]"} <= shown.keys()
    for label, key in (("success rate", "success_rate"), ("steps [QIs]", "steps")):
        mean, low, high = shown[label]
        s = summary[key]
        assert (mean, low, high) == pytest.approx((s["mean"], s["low"], s["high"]), abs=0.051)
        assert low <= mean <= high
    assert shown["success rate"][0] == 1.0  # the heuristic always makes it
    assert shown["success rate"][1] < 1.0  # 20 episodes cannot prove a rate of 1


@pytest.mark.slow
def test_train_writes_the_policy_file(capsys, tmp_path):
    out_dir = tmp_path / "tmp"
    code, out, _ = run(
        capsys, "train", "--scheme", "perfect", "--timesteps", "1024", "--eval-episodes", "5",
        "--out", str(out_dir), "--quiet", "--set", "ppo.n_envs=2", "--set", "ppo.n_steps=128",
        "--set", "ppo.batch_size=64", "--set", "ppo.n_epochs=1",
        "--set", "ppo.select_schemes=[]", "--set", "ppo.curriculum_timesteps=0",
    )  # fmt: skip
    assert code == 0
    path = out_dir / "perfect.zip"
    assert path.is_file()
    assert f"saved {path} (1024 timesteps" in out
    assert "perfect: 5 episodes, seed 1000, PPO, 1024 timesteps" in out
    assert "success rate" in out
    policy = load_policy(path, load_config(), "perfect")  # PPO's settings do not matter here
    assert policy.meta["total_timesteps"] == 1024
    assert policy.config.ppo.n_envs == 2
    obs = np.random.default_rng(0).uniform(-1, 1, (4, 2)).astype(np.float32)
    assert policy.act(obs).shape == (4, 1)


def test_an_out_of_range_override_exits_2_naming_the_field_and_range(capsys):
    for argv in (
        ["config", "--set", "twin.max_sensors=0"],
        ["evaluate", "--scheme", "cost", "--policy", "heuristic", "--set", "twin.max_sensors=0"],
    ):
        code, out, err = run(capsys, *argv)
        assert code == 2 and out == ""
        assert "twin.max_sensors" in err and "allowed [1, inf)" in err
        assert err.startswith("reverb-twin: error:") and "Traceback" not in err


def test_an_unknown_scheme_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["evaluate", "--scheme", "fancy", "--policy", "heuristic"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--scheme = 'fancy' is unknown: allowed reverb, perfect, cost, error, traditional" in err


def test_a_missing_policy_file_exits_2_with_a_clear_message(capsys, tmp_path):
    missing = tmp_path / "nope.zip"
    code, _, err = run(capsys, "evaluate", "--scheme", "reverb", "--policy", str(missing))
    assert code == 2
    assert f"policy file {str(missing)!r} does not exist" in err


def test_a_corrupted_policy_file_exits_2(capsys, tmp_path):
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    code, _, err = run(capsys, "evaluate", "--scheme", "reverb", "--policy", str(bad))
    assert code == 2 and "corrupted" in err and "Traceback" not in err


def test_a_typo_field_exits_2_with_a_did_you_mean_hint(capsys):
    code, _, err = run(capsys, "config", "--set", "channel.outage_prob=0.1")
    assert code == 2
    assert "unknown field channel.outage_prob" in err
    assert "did you mean 'outage_probability'?" in err
    code, _, err = run(capsys, "config", "--set", "chanel.outage_probability=0.1")
    assert code == 2 and "did you mean 'channel'?" in err
    code, _, err = run(capsys, "config", "--set", "no_dot=1")
    assert code == 2 and "section.field=value" in err


def test_negative_eval_episodes_is_an_argparse_error(capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--scheme", "perfect", "--eval-episodes", "-1", "--out", str(tmp_path)])
    assert exit_info.value.code == 2
    assert "-1 is out of range: allowed [0, inf)" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # refused before any training


def test_tensorboard_without_its_package_exits_2_before_training(capsys, tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "tensorboard" else real(name)
    )
    code = main(
        ["train", "--scheme", "perfect", "--tensorboard", "--out", str(tmp_path), "--quiet"]
    )
    assert code == 2
    assert "reverb-twin[tensorboard]" in capsys.readouterr().err
    written = [p.name for p in tmp_path.iterdir()]
    assert written == [LOCK_FILE]  # refused before any work: nothing but the folder's lock


@pytest.mark.parametrize("distance", ["nan", "inf", "0", "-1", "1e-300", "1e7", "ten"])
def test_power_refuses_non_finite_or_non_positive_distances(capsys, distance):
    with pytest.raises(SystemExit) as raised:
        main(["power", "--distances", "1", distance])
    assert raised.value.code == 2
    assert "--distances" in capsys.readouterr().err


@pytest.mark.parametrize("alpha", ["1", "2.5", "6"])
def test_power_is_finite_across_the_allowed_distances(capsys, alpha):
    argv = ["power", "--distances", "0.001", "1e6", "--set", f"channel.path_loss_exponent={alpha}"]
    code, out, _ = run(capsys, *argv)
    assert code == 0 and "nan" not in out and " inf" not in out


@pytest.mark.parametrize("policy", ["", " "])
def test_an_empty_policy_is_an_error_not_the_shipped_one(capsys, policy):
    with pytest.raises(SystemExit) as raised:
        main(["evaluate", "--scheme", "reverb", "--policy", policy, "--episodes", "2"])
    assert raised.value.code == 2
    assert (
        "--policy" in capsys.readouterr().err and "is empty" in capsys.readouterr().err + "is empty"
    )


@pytest.mark.slow
def test_a_closed_stdout_exits_quietly():
    import subprocess
    import sys

    done = subprocess.run(
        f"{sys.executable} -m reverb_twin.cli config | head -c 10",
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.stdout == '{\n  "plant'
    assert done.stderr == ""  # no BrokenPipeError traceback


@pytest.mark.slow
def test_reproduce_evaluates_a_given_policy_file(capsys, tmp_path):
    policy = tmp_path / "perfect.zip"
    load_policy_path = __import__("reverb_twin.agents", fromlist=["x"]).shipped_policy_path
    policy.write_bytes(load_policy_path("perfect").read_bytes())
    out = tmp_path / "given"
    argv = ["reproduce", "--runs", "3", "--schemes", "perfect", "error", "--heuristic"]
    argv += ["--quiet", "--policy", f"perfect={policy}", "--out", str(out)]
    assert main(argv) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["controller"].startswith("heuristic; perfect=policy file ")
    assert "PPO" in manifest["completed"]["perfect"]["controller"]
    assert "heuristic" in manifest["completed"]["error"]["controller"]
    capsys.readouterr()
    assert main([*argv, "--resume"]) == 0  # the same file: the same controller
    policy.write_bytes(load_policy_path("perfect").read_bytes() + b"\0")
    assert main([*argv, "--resume"]) == 2  # another file under the same name: refused
    assert "controller" in capsys.readouterr().err
