"""A curriculum over the model mismatch, for PPO training (``ppo.curriculum_timesteps``).

Under mismatch the reward is rare at first: the car must reach the goal by exploration, and the
twin's belief drifts from the true state. The curriculum starts every training episode's world at
the twin's own model (its assumed parameters, where it knows the true car) and widens each drawn
parameter's range linearly to the configured one over the first T timesteps:

    range_t = c + f_t ([low, high] - c),   f_t = min(1, t / T),

c the twin's value for that parameter (twin.model_parameters, else the nominal one), clipped
into [low, high]. An episode keeps the parameters it drew when it started. The policy's
self-evaluation (:mod:`reverb_twin.agents.selection`) and every evaluation see the full ranges.
"""

from __future__ import annotations

from collections.abc import Mapping

from stable_baselines3.common.callbacks import BaseCallback

from reverb_twin.core.config.schema import Config
from reverb_twin.core.plants.base import nominal_parameters
from reverb_twin.core.world import World

Ranges = Mapping[str, tuple[float, float]]


def model_centres(config: Config, ranges: Ranges, nominal: Mapping[str, float]) -> dict:
    """c per drawn parameter: the twin's assumed value (else nominal), clipped into its range."""
    centres = {}
    for name, (low, high) in ranges.items():
        value = config.twin.model_parameters.get(name, nominal[name])
        centres[name] = min(max(value, low), high)
    return centres


def widened(ranges: Ranges, centres: Mapping[str, float], fraction: float) -> dict:
    """The ranges at ``fraction`` f in [0, 1] of the way from their centres to themselves."""
    return {
        name: (
            centres[name] + fraction * (low - centres[name]),
            centres[name] + fraction * (high - centres[name]),
        )
        for name, (low, high) in ranges.items()
    }


class MismatchCurriculum(BaseCallback):
    """Widen ``world``'s parameter ranges from the twin's model to ``config``'s over
    ``timesteps`` training timesteps (module doc)."""

    def __init__(self, world: World, config: Config, timesteps: int) -> None:
        super().__init__()
        self.world, self.timesteps = world, timesteps
        self.full = dict(config.plant.parameter_ranges)
        self.centres = model_centres(config, self.full, nominal_parameters(world.plant))
        world.parameter_ranges = widened(self.full, self.centres, 0.0)

    def _on_step(self) -> bool:
        fraction = min(1.0, self.num_timesteps / self.timesteps)
        self.world.parameter_ranges = widened(self.full, self.centres, fraction)
        return True

    def _on_training_end(self) -> None:
        self.world.parameter_ranges = self.full
