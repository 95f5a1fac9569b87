"""Training that evaluates itself (agents/selection.py): the score against a literal loop over
single envs, derived seeds, the attempts recorded in the policy's meta, and the config checks."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.agents.policy_file import policy_from_bytes
from reverb_twin.agents.ppo import train
from reverb_twin.agents.selection import attempt_seed, score
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.loading import load_config
from reverb_twin.envs import TwinEnv

TINY = {
    "ppo.n_envs": 2,
    "ppo.n_steps": 128,
    "ppo.batch_size": 128,
    "ppo.n_epochs": 1,
    "ppo.total_timesteps": 512,
    "ppo.select_schemes": ["perfect"],
    "ppo.select_every": 256,
    "ppo.select_episodes": 3,
}


class _Heuristic:
    """The energy-pumping controller with the two attributes score() reads from a policy."""

    def __init__(self, scheme, config):
        self.scheme, self.config = scheme, config
        self._controller = EnergyPumpingController(scheme, config)

    def act(self, observation):
        return self._controller.act(observation)


@pytest.mark.parametrize("scheme", ["perfect", "traditional"])
@pytest.mark.parametrize("limit", [100, 200])
def test_score_equals_a_loop_over_single_envs(scheme, limit):
    config = load_config(overrides={"plant.max_episode_steps": limit})
    policy = _Heuristic(scheme, config)
    success, steps = score(policy, 6, seed=40)
    goals, lengths = [], []
    for i in range(6):
        env = TwinEnv(scheme, config=config)
        obs, _ = env.reset(seed=40 + i)
        for t in range(1, limit + 1):
            obs, _, terminated, truncated, _ = env.step(policy.act(obs[None])[0])
            if terminated or truncated:
                goals.append(terminated)
                lengths.append(t)
                break
    assert success == pytest.approx(np.mean(goals)) and steps == pytest.approx(np.mean(lengths))


def test_attempt_seeds_are_the_seed_then_distinct_draws():
    assert attempt_seed(7, 0) == 7
    seeds = {attempt_seed(s, k) for s in range(5) for k in range(1, 4)}
    assert len(seeds) == 15 and all(0 <= s < 2**31 for s in seeds)
    assert attempt_seed(3, 2) == attempt_seed(3, 2)


@pytest.mark.slow
def test_a_training_that_never_passes_records_every_attempt_and_keeps_the_best():
    # 20 QIs are too few to reach the goal: no score can pass, so every attempt runs.
    config = load_config(overrides={**TINY, "plant.max_episode_steps": 20, "ppo.max_attempts": 2})
    policy = train("perfect", config, seed=5, progress=False)
    selection = policy.meta["selection"]
    assert not selection["passed"]
    attempts = selection["attempts"]
    assert [a["seed"] for a in attempts] == [5, attempt_seed(5, 1)]
    for attempt in attempts:
        # Scores at 256 and 512 timesteps, then the final policy's.
        assert [s["timesteps"] for s in attempt["scores"]] == [256, 512, 512]
        assert all(s["success"] == 0.0 and s["steps"] == 20 for s in attempt["scores"])
    assert selection["chosen_attempt"] == 0 and policy.meta["seed"] == 5


@pytest.mark.slow
def test_the_first_passing_attempt_is_kept_and_its_score_reproduces():
    config = load_config(overrides={**TINY, "ppo.select_min_success": 0.0})
    policy = train("perfect", config, seed=2, progress=False)
    selection = policy.meta["selection"]
    assert selection["passed"] and len(selection["attempts"]) == 1
    best = selection["attempts"][0]
    # The kept weights are the scored ones: the policy as saved scores the same again.
    again = policy_from_bytes(policy.to_bytes())
    assert score(again, 3, 5000) == (best["best_success"], best["best_steps"])
    assert policy.meta["total_timesteps"] == best["best_timesteps"]


@pytest.mark.slow
def test_an_unselected_scheme_trains_as_before():
    config = load_config(overrides=TINY)
    assert "selection" not in train("cost", config, seed=0, progress=False).meta


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (["nope"], r"ppo\.select_schemes\[0\] = 'nope' is unknown: allowed reverb, perfect"),
        ([3], r"ppo\.select_schemes\[0\] must be a string, got 3"),
        ([{"a": 1}], r"ppo\.select_schemes\[0\] must be a string, got \{'a': 1\}"),
        ("traditional", r"ppo\.select_schemes must be a list of schemes"),
    ],
)
def test_bad_select_schemes_name_the_field(value, message):
    with pytest.raises(ConfigError, match=message):
        load_config(overrides={"ppo.select_schemes": value})


def test_bad_selection_counts_name_the_field():
    with pytest.raises(ConfigError, match=r"ppo\.max_attempts"):
        load_config(overrides={"ppo.max_attempts": 0})
    with pytest.raises(ConfigError, match=r"ppo\.select_min_success"):
        load_config(overrides={"ppo.select_min_success": 1.5})


@pytest.mark.slow
def test_train_reports_every_attempt(tmp_path, capsys):
    from reverb_twin.cli import main

    sets = [f"--set={k}={v}" for k, v in TINY.items() if k != "ppo.select_schemes"]
    sets += ["--set=ppo.select_schemes=['perfect']", "--set=plant.max_episode_steps=20"]
    sets += ["--set=ppo.max_attempts=2"]
    code = main(["train", "--scheme", "perfect", "--out", str(tmp_path), "--quiet", *sets])
    out = capsys.readouterr().out
    assert code == 0
    assert (
        "attempt 1, seed 0: best 0% success, 20.0 steps at 256 timesteps, of 3 scores (kept)" in out
    )
    assert f"attempt 2, seed {attempt_seed(0, 1)}: best 0% success" in out
    assert "no attempt passed" in out
