"""The true world: the plant with its process noise, and the SAs that read it.

Under model mismatch (``plant.parameter_ranges``) each episode's plant has its own physical
parameters, drawn when the episode starts from the episode's own random stream
(:meth:`World.draw_parameters`), so a run is reproducible by its index. The twin's model keeps
its own assumed values (``twin.model_parameters``).

The digital twin never sees the true state. Each QI it decides which SAs report and asks the
world for their readings (:meth:`World.observe`); only a perfect sensor (Perfect's oracle)
also returns the exact state. The evaluator, which sees both worlds, lives in the simulation
layer (:mod:`reverb_twin.simulation.accumulator`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from reverb_twin.core.plants import Plant, noisy_step, with_parameters
from reverb_twin.core.radio.sensors import SensorNetwork
from reverb_twin.core.random_streams import RandomSource, uniform


@dataclass(frozen=True)
class Readings:
    """What the scheduled SAs reported in one QI, per episode."""

    values: np.ndarray  # (B, M, D), NaN where an SA was not scheduled
    exact_state: np.ndarray | None = None  # (B, K), from a perfect sensor only


Observer = Callable[[np.ndarray, bool], Readings]
"""``observe(mask, exact)``: the readings of the SAs in ``mask`` (B, M); with ``exact``, also
the exact state (a perfect sensor)."""


class World:
    """The plant and the SA network of a batch of episodes.

    ``parameter_ranges`` maps a physical parameter of the plant to the [low, high] it is drawn
    from, uniformly, per episode; empty, every episode is the nominal ``plant``.
    """

    def __init__(
        self,
        plant: Plant,
        network: SensorNetwork,
        parameter_ranges: Mapping[str, tuple[float, float]] | None = None,
    ) -> None:
        self.plant, self.network = plant, network
        self.parameter_ranges = dict(parameter_ranges or {})
        with_parameters(plant, {name: low for name, (low, _) in self.parameter_ranges.items()})

    def draw_parameters(self, n: int, rng: RandomSource) -> dict[str, np.ndarray]:
        """n episodes' physical parameters {name: (n,)}, one uniform draw per parameter in the
        order of ``parameter_ranges``; nothing is drawn without mismatch."""
        if not self.parameter_ranges:
            return {}
        unit = uniform(rng, n, (len(self.parameter_ranges),))
        return {
            name: low + (high - low) * unit[:, j]
            for j, (name, (low, high)) in enumerate(self.parameter_ranges.items())
        }

    def advance(
        self,
        state: np.ndarray,
        action: np.ndarray,
        rng: RandomSource,
        parameters: Mapping[str, np.ndarray] | None = None,
    ) -> np.ndarray:
        """s_t = clip(f(s_{t-1}) + B a_{t-1} + u_t) (eq. dynamic_model), for a batch whose
        episodes have the physical ``parameters`` {name: (B,)} (the plant's own without)."""
        plant = with_parameters(self.plant, parameters) if parameters else self.plant
        return noisy_step(plant, state, action, rng)

    def observe(
        self, state: np.ndarray, mask: np.ndarray, rng: RandomSource, exact: bool = False
    ) -> Readings:
        """The readings o_m = H_m s + w_m of the SAs in ``mask``; the exact state if asked."""
        values = self.network.observe(state, mask, rng)
        return Readings(values, np.array(state, dtype=np.float64) if exact else None)

    def observer(self, state: np.ndarray, rng: RandomSource) -> Observer:
        """:meth:`observe` of ``state`` with ``rng``, for :meth:`DigitalTwin.step`."""
        return lambda mask, exact: self.observe(state, mask, rng, exact)
