"""The episode accumulator against a literal reference loop: every column, a plant with an
angle (wrapped errors), the success window of a plant whose episodes do not end at the goal,
and the tallies of shadow scheduling (the optimality gap's columns)."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import MountainCar
from reverb_twin.core.plants.pendulum import Pendulum
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.simulation.accumulator import EpisodeAccumulator, ShadowAccumulator
from reverb_twin.simulation.montecarlo import run_generator
from reverb_twin.stats.columns import (
    compared_schedulers,
    episode_columns,
    shadow_columns,
    shadows_of,
)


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


def test_shadow_tallies_equal_a_literal_loop():
    """Random QIs of 5 episodes that end at different QIs, with ties, QIs where optimal needs
    nobody and QIs where either misses xi_bar: every shadow column against a plain loop."""
    rng = np.random.default_rng(7)
    n, shadow = 5, ("optimal", "energy")
    lengths = [0, 1, 4, 9, 12]  # episode 0 never steps: empty maxima
    tally = ShadowAccumulator(n, shadow)
    qis = {i: [] for i in range(n)}
    for t in range(max(lengths)):
        rows = np.array([i for i in range(n) if t < lengths[i]])
        best = rng.choice([0.0, 0.5, 1.0], len(rows))
        power = {"optimal": best, "energy": best * rng.choice([1.0, 1.5], len(rows))}
        own = best + rng.choice([0.0, 0.0, 0.25], len(rows))
        met = {s: rng.random(len(rows)) < 0.8 for s in shadow}
        own_met = rng.random(len(rows)) < 0.8
        tally.add(rows, own, own_met, power, met)
        for pos, i in enumerate(rows):
            qis[int(i)].append(
                {
                    "own": (own[pos], own_met[pos]),
                    **{s: (power[s][pos], met[s][pos]) for s in shadow},
                }
            )
    columns = tally.columns()
    assert list(columns) == shadow_columns(shadow)
    for i, steps in qis.items():
        for s in shadow:
            assert columns[f"shadow_{s}_power_sum_w"][i] == pytest.approx(
                sum(q[s][0] for q in steps)
            )
            assert columns[f"shadow_{s}_met_qis"][i] == sum(q[s][1] for q in steps)
        for c in ("own", "energy"):
            both = [q for q in steps if q[c][1] and q["optimal"][1]]
            gaps = [q[c][0] - q["optimal"][0] for q in both]
            ratios = [q[c][0] / q["optimal"][0] for q in both if q["optimal"][0] > 0]
            assert columns[f"gap_{c}_both_met_qis"][i] == len(both)
            assert columns[f"gap_{c}_equal_qis"][i] == sum(g == 0 for g in gaps)
            sending = [q[c][0] - q["optimal"][0] for q in both if q["optimal"][0] > 0]
            assert columns[f"gap_{c}_transmit_qis"][i] == len(sending)
            assert columns[f"gap_{c}_transmit_equal_qis"][i] == sum(g == 0 for g in sending)
            assert columns[f"gap_{c}_power_w"][i] == pytest.approx(sum(q[c][0] for q in both))
            assert columns[f"gap_{c}_optimal_power_w"][i] == pytest.approx(
                sum(q["optimal"][0] for q in both)
            )
            assert columns[f"gap_{c}_max_w"][i] == max(gaps, default=0.0)
            assert columns[f"gap_{c}_max_ratio"][i] == max(ratios, default=1.0)
    assert columns["gap_own_max_w"].max() > 0 and columns["gap_own_equal_qis"].sum() > 0


def test_shadow_columns_follow_the_run_columns_and_are_found_again():
    features = ["position", "velocity"]
    base = episode_columns(features)
    full = episode_columns(features, ("optimal", "energy"))
    assert full[: len(base)] == base
    assert shadows_of(full) == ("optimal", "energy") and shadows_of(base) == ()
    assert shadows_of(episode_columns(features, ("energy",))) == ("energy",)
    assert compared_schedulers(("optimal",)) == ("own",)
    assert compared_schedulers(("energy",)) == ()
