"""The curriculum over the model mismatch: ranges widen from the twin's model to the config's."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.agents.curriculum import MismatchCurriculum, model_centres, widened
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import MountainCar
from reverb_twin.envs.vector import episode_streams


def test_widened_interpolates_each_end_from_the_centre():
    ranges = {"drag": (0.0, 0.02), "power": (0.001, 0.002)}
    centres = {"drag": 0.01, "power": 0.0015}
    assert widened(ranges, centres, 0.0) == {"drag": (0.01, 0.01), "power": (0.0015, 0.0015)}
    half = widened(ranges, centres, 0.5)
    np.testing.assert_allclose(half["drag"], (0.005, 0.015))
    np.testing.assert_allclose(half["power"], (0.00125, 0.00175))
    assert widened(ranges, centres, 1.0) == ranges


def test_centres_are_the_twins_values_clipped_into_the_range_else_nominal():
    config = load_config(
        overrides={
            "plant.parameter_ranges": {"drag": [0.0, 0.02], "power": [0.001, 0.0012]},
            "twin.model_parameters": {"drag": 0.05},
        }
    )
    centres = model_centres(config, config.plant.parameter_ranges, MountainCar.nominal)
    assert centres == {"drag": 0.02, "power": 0.0012}  # 0.05 and the nominal 0.0015, clipped


@pytest.mark.parametrize(
    ("done", "fraction"), [(0, 0.0), (15_000, 0.5), (30_000, 1.0), (90_000, 1.0)]
)
def test_the_callback_sets_the_worlds_ranges_by_timesteps(done, fraction):
    config = load_config()
    engine = TwinEngine(config, "perfect", 64)
    callback = MismatchCurriculum(engine.world, config, 30_000)
    callback.num_timesteps = done
    callback._on_step()
    low, high = config.plant.parameter_ranges["drag"]
    centre = config.twin.model_parameters["drag"]
    expected = (centre + fraction * (low - centre), centre + fraction * (high - centre))
    np.testing.assert_allclose(engine.world.parameter_ranges["drag"], expected)
    engine.reset(np.arange(64), episode_streams(0, 64))
    drawn = engine.true_parameters["drag"]
    assert (drawn >= expected[0] - 1e-15).all() and (drawn <= expected[1] + 1e-15).all()
    callback._on_training_end()
    assert engine.world.parameter_ranges == dict(config.plant.parameter_ranges)
