"""The true world: the plant with its process noise, and the SAs that read it.

The digital twin never sees the true state. Each QI it decides which SAs report and asks the
world for their readings (:meth:`World.observe`); only a perfect sensor (Perfect's oracle)
also returns the exact state. The evaluator, which sees both worlds, lives in the simulation
layer (:mod:`reverb_twin.simulation.accumulator`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from reverb_twin.core.plants import Plant, noisy_step
from reverb_twin.core.radio.sensors import SensorNetwork
from reverb_twin.core.random_streams import RandomSource


@dataclass(frozen=True)
class Readings:
    """What the scheduled SAs reported in one QI, per episode."""

    values: np.ndarray  # (B, M, D), NaN where an SA was not scheduled
    exact_state: np.ndarray | None = None  # (B, K), from a perfect sensor only


Observer = Callable[[np.ndarray, bool], Readings]
"""``observe(mask, exact)``: the readings of the SAs in ``mask`` (B, M); with ``exact``, also
the exact state (a perfect sensor)."""


class World:
    """The plant and the SA network of a batch of episodes."""

    def __init__(self, plant: Plant, network: SensorNetwork) -> None:
        self.plant, self.network = plant, network

    def advance(self, state: np.ndarray, action: np.ndarray, rng: RandomSource) -> np.ndarray:
        """s_t = clip(f(s_{t-1}) + B a_{t-1} + u_t) (eq. dynamic_model), for a batch."""
        return noisy_step(self.plant, state, action, rng)

    def observe(
        self, state: np.ndarray, mask: np.ndarray, rng: RandomSource, exact: bool = False
    ) -> Readings:
        """The readings o_m = H_m s + w_m of the SAs in ``mask``; the exact state if asked."""
        values = self.network.observe(state, mask, rng)
        return Readings(values, np.array(state, dtype=np.float64) if exact else None)

    def observer(self, state: np.ndarray, rng: RandomSource) -> Observer:
        """:meth:`observe` of ``state`` with ``rng``, for :meth:`DigitalTwin.step`."""
        return lambda mask, exact: self.observe(state, mask, rng, exact)
