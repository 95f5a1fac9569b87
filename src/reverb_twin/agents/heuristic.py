"""An energy-pumping controller that needs no training.

Push in the direction of the believed velocity, which pumps energy into the car until it climbs
the right hill. For REVERB it also sets eta by a fixed rule: the DT's own requirement (eta_min)
far from the goal, and ``eta_near_goal`` once the believed position passes ``near_goal``, where
precise force control matters (the paper's Fig. 3(d)-(f) reading).
"""

from __future__ import annotations

import numpy as np

from reverb_twin.core.config.checks import out_of_range
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import check_scheme
from reverb_twin.core.plants import make_plant
from reverb_twin.core.plants.base import state_dim
from reverb_twin.core.schemes import get_scheme


class EnergyPumpingController:
    """Force = sign(believed velocity); eta by position (REVERB only)."""

    def __init__(
        self, scheme: str, config: Config, eta_near_goal: float = 1e4, near_goal: float = 0.2
    ) -> None:
        self.scheme = check_scheme(scheme)
        if config.plant.name != "mountain_car":
            raise ValueError(
                f"the energy-pumping heuristic drives mountain_car, not {config.plant.name!r}: "
                "train a policy for that plant (reverb-twin train) instead"
            )
        agent = config.agent
        if not agent.eta_min <= eta_near_goal <= agent.eta_max:
            raise out_of_range(
                "eta_near_goal",
                eta_near_goal,
                f"[eta_min = {agent.eta_min}, eta_max = {agent.eta_max}]",
            )
        plant = make_plant(config.plant.name, config.plant.process_noise_cov)
        self._low, self._high = plant.low, plant.high
        self.k = state_dim(plant)
        self.near_goal = near_goal
        # The inverse of the env's log-scale eta map, so the rule is stated in eta itself.
        span = np.log(agent.eta_max) - np.log(agent.eta_min)
        self._u_near = 2.0 * (np.log(eta_near_goal) - np.log(agent.eta_min)) / span - 1.0
        self.uses_eta = get_scheme(scheme).requests_accuracy

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Push along the velocity's sign (and ask for eta near the goal).

        :param observation: env observations (B, obs_dim) or (obs_dim,), features scaled to [-1, 1].
        :returns: actions (B, action_dim), float32.
        """
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float64))
        state = (obs[:, : self.k] + 1.0) / 2.0 * (self._high - self._low) + self._low
        force = np.where(state[:, 1] >= 0.0, 1.0, -1.0)
        if not self.uses_eta:
            return force[:, None].astype(np.float32)
        u = np.where(state[:, 0] > self.near_goal, self._u_near, -1.0)
        return np.column_stack([force, np.repeat(u[:, None], self.k, axis=1)]).astype(np.float32)

    def describe(self) -> str:
        """A one-line description of the controller, for reports and manifests."""
        return f"energy-pumping heuristic (near_goal={self.near_goal})"
