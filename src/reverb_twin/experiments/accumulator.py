"""Per-episode tallies of a batch of Monte Carlo runs (DESIGN.md, 'Metrics').

The evaluator sees both worlds: the true state from the plant and the DT's belief. It sums, per
episode, the QIs, the transmit power and energy, the SAs scheduled, the squared estimation error
of each feature (an angle's error wrapped to [-pi, pi)), the QIs whose posterior met that QI's
requirement, and the returns; and it keeps which of the last ``success_window`` QIs were at the
plant's goal. The twin itself keeps none of this: it only ever sees readings.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from reverb_twin.plants.base import Plant, feature_names, periodic, wrap_residual


def episode_columns(features: Sequence[str]) -> list[str]:
    """The columns of an episode table, in order, for a plant with these feature names."""
    return [
        "scheme",
        "run",
        "seed",
        "success",
        "goal_share",
        "steps",
        "power_sum_w",
        "energy_j",
        "sensors_per_qi",
        *[f"rmse_{name}" for name in features],
        "requirement_share",
        "env_return",
        "shaped_return",
    ]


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
