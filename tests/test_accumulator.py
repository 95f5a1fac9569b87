"""The episode accumulator against a literal reference loop: every column, a plant with an
angle (wrapped errors), and the success window of a plant whose episodes do not end at the goal."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.config import load_config
from reverb_twin.envs.engine import TwinEngine
from reverb_twin.experiments.accumulator import EpisodeAccumulator, episode_columns
from reverb_twin.experiments.montecarlo import run_generator
from reverb_twin.gaussian import EpisodeStreams
from reverb_twin.plants import MountainCar
from reverb_twin.plants.pendulum import Pendulum


def test_columns_equal_a_literal_loop_over_a_real_run():
    config, n = load_config(), 6
    engine = TwinEngine(config, "reverb", n)
    controller = EnergyPumpingController("reverb", config)
    rngs = EpisodeStreams([run_generator(4, r) for r in range(n)])
    obs = engine.reset(np.arange(n), rngs)
    tally = EpisodeAccumulator(n, engine.plant, config.channel.max_latency_s)
    log = {i: [] for i in range(n)}
    active = np.arange(n)
    while active.size:
        out = engine.step(controller.act(obs[active]), rngs[active], active)
        obs[active] = out.observation
        tally.add(active, out.info, out.reward, out.env_reward)
        for pos, i in enumerate(active):
            log[int(i)].append({k: v[pos] for k, v in out.info.items()} | {"r": out.reward[pos]})
        active = active[~(out.terminated | out.truncated)]
    columns = tally.columns("reverb", np.arange(10, 10 + n), seed=4)
    assert list(columns) == episode_columns(["position", "velocity"])
    for i, qis in log.items():
        err = np.array([q["belief_mean"] - q["true_state"] for q in qis])
        met = [np.all(q["belief_variance"] <= q["xi2_bar"]) for q in qis]
        assert columns["run"][i] == 10 + i and columns["steps"][i] == len(qis)
        assert columns["success"][i] == MountainCar().at_goal(qis[-1]["true_state"][None])[0]
        assert columns["power_sum_w"][i] == pytest.approx(sum(q["power"] for q in qis))
        assert columns["energy_j"][i] == pytest.approx(columns["power_sum_w"][i] * 5e-3)
        assert columns["sensors_per_qi"][i] == pytest.approx(
            np.mean([q["mask"].sum() for q in qis])
        )
        assert columns["rmse_position"][i] == pytest.approx(np.sqrt(np.mean(err[:, 0] ** 2)))
        assert columns["rmse_velocity"][i] == pytest.approx(np.sqrt(np.mean(err[:, 1] ** 2)))
        assert columns["requirement_share"][i] == pytest.approx(np.mean(met))
        assert columns["shaped_return"][i] == pytest.approx(sum(q["r"] for q in qis))
    assert columns["success"].sum() == n  # the heuristic reaches the goal


def _info(truth, mean, n_sensors=3):
    n = len(truth)
    return {
        "true_state": np.asarray(truth, float),
        "belief_mean": np.asarray(mean, float),
        "belief_variance": np.full((n, 2), 1e-4),
        "xi2_bar": np.full((n, 2), 1e-3),
        "power": np.ones(n),
        "mask": np.ones((n, n_sensors), bool),
    }


def test_angle_errors_wrap_and_the_goal_window_counts_the_last_qis():
    plant = Pendulum()
    tally = EpisodeAccumulator(2, plant, slot_seconds=1.0)
    # An estimate of 3.1 rad for a true -3.1 rad is 0.083 rad off, not 6.2.
    tally.add(np.arange(2), _info([[-3.1, 0.0], [0.1, 0.0]], [[3.1, 0.0], [0.1, 0.0]]), 0, 0)
    columns = tally.columns("error", np.arange(2), seed=0)
    assert columns["rmse_theta"][0] == pytest.approx(2 * np.pi - 6.2)
    assert columns["goal_share"].tolist() == [0.0, 1.0]
    # Episode 0 upright for its last 100 of 150 QIs: success 1 and a goal share of 1.0; episode 1
    # upright for 40 of its last 100: 0.4, and it ends down, so no success.
    tally = EpisodeAccumulator(2, plant, slot_seconds=1.0)
    for t in range(150):
        up = [t >= 50, 90 <= t < 130]
        theta = np.where(up, 0.0, 2.0)
        truth = np.column_stack([theta, np.zeros(2)])
        tally.add(np.arange(2), _info(truth, truth), 0, 0)
    columns = tally.columns("error", np.arange(2), seed=0)
    assert columns["goal_share"].tolist() == [1.0, 0.4]
    assert columns["success"].tolist() == [1, 0]
    assert plant.success_window == 100
