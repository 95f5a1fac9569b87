"""Per-episode tallies of a batch of Monte Carlo runs (docs/design.md, 'Metrics').

The evaluator sees both worlds: the true state from the plant and the DT's belief. It sums, per
episode, the QIs, the transmit power and energy, the SAs scheduled, the squared estimation error
of each feature (an angle's error wrapped to [-pi, pi)), the QIs whose posterior met that QI's
requirement, and the returns; and it keeps which of the last ``success_window`` QIs were at the
plant's goal. The twin itself keeps none of this: it only ever sees readings.

A run may also be scored against other schedulers on its own QIs (shadow scheduling,
:class:`ShadowAccumulator`): each QI's problem (the run's prior, xi_bar^2, C and the
schedulable SAs) is solved again by the exact minimum-power scheduler ``optimal`` and by
``energy``, whose choices are never acted on. The episode table then gains the columns of
:func:`shadow_columns`, after the others."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from reverb_twin.core.plants.base import Plant, feature_names, periodic, wrap_residual
from reverb_twin.stats.columns import EQUAL_RTOL, GAP_REFERENCE, compared_schedulers


class EpisodeAccumulator:
    """Running sums for n episodes of one plant; :meth:`columns` gives the episode table."""

    def __init__(self, n: int, plant: Plant, slot_seconds: float) -> None:
        self.plant = plant
        self.names = feature_names(plant)
        self.angles = periodic(plant)
        self.slot_seconds = slot_seconds
        self.window = plant.success_window
        self.steps = np.zeros(n, np.int64)
        self.power_sum = np.zeros(n)
        self.energy = np.zeros(n)
        self.sensors_sum = np.zeros(n, np.int64)
        self.squared_error = np.zeros((n, len(self.names)))
        self.requirement_met = np.zeros(n, np.int64)
        self.env_return = np.zeros(n)
        self.shaped_return = np.zeros(n)
        self.at_goal = np.zeros((n, self.window), dtype=bool)  # a ring of the last QIs

    def add(self, rows: np.ndarray, info: dict[str, np.ndarray], reward, env_reward) -> None:
        """Tally one QI of episodes ``rows`` from the engine's step ``info`` and rewards."""
        truth = info["true_state"]
        error = wrap_residual(info["belief_mean"] - truth, self.angles)
        slot = self.steps[rows] % self.window
        self.steps[rows] += 1
        self.power_sum[rows] += info["power"]
        self.energy[rows] += info["power"] * self.slot_seconds
        self.sensors_sum[rows] += info["mask"].sum(axis=1)
        self.squared_error[rows] += error**2
        met = np.all(info["belief_variance"] <= info["xi2_bar"], axis=1)
        self.requirement_met[rows] += met
        self.env_return[rows] += env_reward
        self.shaped_return[rows] += reward
        self.at_goal[rows, slot] = self.plant.at_goal(truth)

    def columns(self, scheme: str, run_ids: np.ndarray, seed: int) -> dict[str, np.ndarray]:
        """The episode table, :func:`episode_columns` in order, one row per episode.

        ``success`` is whether the episode's last QI was at the goal: for a plant whose episodes
        end there (Mountain Car) it is "reached the goal"; ``goal_share`` is the share of its
        last ``success_window`` QIs at the goal (Pendulum: held upright).
        """
        n = len(run_ids)
        last = (np.maximum(self.steps, 1) - 1) % self.window
        ended_at_goal = self.at_goal[np.arange(n), last] & (self.steps > 0)
        steps = np.maximum(self.steps, 1)
        rmse = np.sqrt(self.squared_error / steps[:, None])
        seen = np.minimum(self.steps, self.window)
        columns = {
            "scheme": np.full(n, scheme),
            "run": run_ids.astype(np.int64),
            "seed": np.full(n, seed, dtype=np.int64),
            "success": ended_at_goal.astype(np.int64),
            "goal_share": self.at_goal.sum(axis=1) / np.maximum(seen, 1),
            "steps": self.steps.copy(),
            "power_sum_w": self.power_sum.copy(),
            "energy_j": self.energy.copy(),
            "sensors_per_qi": self.sensors_sum / steps,
            **{f"rmse_{name}": rmse[:, k] for k, name in enumerate(self.names)},
            "requirement_share": self.requirement_met / steps,
            "env_return": self.env_return.copy(),
            "shaped_return": self.shaped_return.copy(),
        }
        return columns


class ShadowAccumulator:
    """Running sums of n episodes scored against the ``shadow`` schedulers on their own QIs;
    :meth:`columns` gives the columns of :func:`shadow_columns`."""

    def __init__(self, n: int, shadow: Sequence[str]) -> None:
        self.shadow = tuple(shadow)
        self.compared = compared_schedulers(self.shadow)
        self.power = {s: np.zeros(n) for s in self.shadow}
        self.met = {s: np.zeros(n, np.int64) for s in self.shadow}
        self.both = {c: np.zeros(n, np.int64) for c in self.compared}
        self.equal = {c: np.zeros(n, np.int64) for c in self.compared}
        self.transmit = {c: np.zeros(n, np.int64) for c in self.compared}
        self.transmit_equal = {c: np.zeros(n, np.int64) for c in self.compared}
        self.power_both = {c: np.zeros(n) for c in self.compared}
        self.reference_both = {c: np.zeros(n) for c in self.compared}
        # -inf until a QI where both meet: an empty maximum, reported as no gap.
        self.max_gap = {c: np.full(n, -np.inf) for c in self.compared}
        self.max_ratio = {c: np.full(n, -np.inf) for c in self.compared}

    def add(
        self,
        rows: np.ndarray,
        own_power: np.ndarray,
        own_met: np.ndarray,
        power: Mapping[str, np.ndarray],
        met: Mapping[str, np.ndarray],
    ) -> None:
        """Tally one QI of episodes ``rows``: the run's own power (n,) [W] and whether its
        posterior met xi_bar^2 (n,), and each shadow's on the same problem."""
        for s in self.shadow:
            self.power[s][rows] += power[s]
            self.met[s][rows] += met[s]
        if not self.compared:
            return
        reference, reference_met = power[GAP_REFERENCE], met[GAP_REFERENCE]
        transmits = reference > 0
        for c in self.compared:
            mine, mine_met = (own_power, own_met) if c == "own" else (power[c], met[c])
            both = mine_met & reference_met
            equal = both & np.isclose(mine, reference, rtol=EQUAL_RTOL, atol=0.0)
            self.both[c][rows] += both
            self.equal[c][rows] += equal
            self.transmit[c][rows] += both & transmits
            self.transmit_equal[c][rows] += equal & transmits
            self.power_both[c][rows] += np.where(both, mine, 0.0)
            self.reference_both[c][rows] += np.where(both, reference, 0.0)
            gap = np.where(both, mine - reference, -np.inf)
            self.max_gap[c][rows] = np.maximum(self.max_gap[c][rows], gap)
            ratio = np.where(both & transmits, mine / np.where(transmits, reference, 1.0), -np.inf)
            self.max_ratio[c][rows] = np.maximum(self.max_ratio[c][rows], ratio)

    def columns(self) -> dict[str, np.ndarray]:
        """The columns of :func:`shadow_columns`, one entry per episode."""
        columns: dict[str, np.ndarray] = {}
        for s in self.shadow:
            columns[f"shadow_{s}_power_sum_w"] = self.power[s].copy()
            columns[f"shadow_{s}_met_qis"] = self.met[s].copy()
        for c in self.compared:
            columns[f"gap_{c}_both_met_qis"] = self.both[c].copy()
            columns[f"gap_{c}_equal_qis"] = self.equal[c].copy()
            columns[f"gap_{c}_transmit_qis"] = self.transmit[c].copy()
            columns[f"gap_{c}_transmit_equal_qis"] = self.transmit_equal[c].copy()
            columns[f"gap_{c}_power_w"] = self.power_both[c].copy()
            columns[f"gap_{c}_optimal_power_w"] = self.reference_both[c].copy()
            gap, ratio = self.max_gap[c], self.max_ratio[c]
            columns[f"gap_{c}_max_w"] = np.where(np.isneginf(gap), 0.0, gap)
            columns[f"gap_{c}_max_ratio"] = np.where(np.isneginf(ratio), 1.0, ratio)
        return columns
