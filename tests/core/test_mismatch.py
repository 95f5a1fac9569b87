"""Model mismatch: per-episode physical parameters of the true world, the twin's own model."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import EXACT_MODEL
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import MountainCar, Pendulum, make_plant, with_parameters
from reverb_twin.core.random_streams import EpisodeStreams

EXACT = {"plant.parameter_ranges": {}, "twin.model_parameters": {}, "twin.model_error_cov": None}


def streams(seeds) -> EpisodeStreams:
    return EpisodeStreams([np.random.default_rng(s) for s in seeds])


def literal_car_velocity(state, force, power, gravity, drag):
    """Gymnasium's velocity update, one episode at a time, with a drag term."""
    out = []
    for (x, v), a, p, g, c in zip(state, force, power, gravity, drag, strict=True):
        a = min(max(a, -1.0), 1.0)
        out.append(min(max(v + a * p - g * np.cos(3 * x) - c * v, -0.07), 0.07))
    return np.array(out)


def test_per_episode_parameters_match_a_literal_loop():
    rng = np.random.default_rng(0)
    n = 500
    state = np.column_stack([rng.uniform(-1.1, 0.5, n), rng.uniform(-0.06, 0.06, n)])
    force = rng.uniform(-1.5, 1.5, n)
    values = {
        "power": rng.uniform(0.001, 0.002, n),
        "gravity": rng.uniform(0.002, 0.003, n),
        "drag": rng.uniform(0.0, 0.05, n),
    }
    car = with_parameters(MountainCar(), values)
    expected = literal_car_velocity(state, force, *values.values())
    np.testing.assert_allclose(car.step(state, force)[:, 1], expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("plant", "values"),
    [
        (MountainCar(), {"power": 0.0012, "gravity": 0.003, "drag": 0.03}),
        (Pendulum(), {"g": 9.0, "m": 1.3, "length": 0.8, "damping": 0.4}),
    ],
)
def test_jacobian_with_other_parameters_matches_central_differences(plant, values):
    model = with_parameters(plant, values)
    rng = np.random.default_rng(3)
    state = rng.uniform(0.5 * model.low, 0.5 * model.high, (200, 2))
    action = rng.uniform(-0.3, 0.3, (200, 1))
    h = 1e-7
    numeric = np.empty((200, 2, 2))
    for j in range(2):
        step = np.zeros(2)
        step[j] = h
        numeric[:, :, j] = (model.step(state + step, action) - model.step(state - step, action)) / (
            2 * h
        )
    free = np.abs(model.step(state, action)[:, 1]) < 0.99 * model.high[1]
    np.testing.assert_allclose(model.jacobian(state, action)[free], numeric[free], atol=1e-7)


def test_nominal_parameters_are_gymnasiums_and_zero_drag_changes_nothing():
    rng = np.random.default_rng(1)
    state = np.column_stack([rng.uniform(-1.1, 0.5, 100), rng.uniform(-0.06, 0.06, 100)])
    force = rng.uniform(-1, 1, 100)
    car = MountainCar()
    assert (car.power, car.gravity, car.drag) == (0.0015, 0.0025, 0.0)
    np.testing.assert_array_equal(
        with_parameters(car, {"drag": np.zeros(100)}).step(state, force), car.step(state, force)
    )


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"wind": 1.0}, r"mountain_car has no parameter 'wind': allowed \['drag', 'gravity'"),
        ({"drag": -0.1}, r"parameter drag must be in \[0.0, 0.5\]"),
        ({"drag": np.array([0.1, np.nan])}, r"parameter drag must be in"),
    ],
)
def test_a_bad_parameter_is_refused(values, message):
    with pytest.raises(ValueError, match=message):
        make_plant("mountain_car", None, values)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            {"plant.parameter_ranges": {"wind": [0, 1]}},
            r"unknown parameter plant.parameter_ranges.wind",
        ),
        (
            {"plant.parameter_ranges": {"drag": [0.02, 0.01]}},
            r"drag = \[0.02, 0.01\] must have low <= high",
        ),
        (
            {"plant.parameter_ranges": {"drag": [0.0, 0.9]}},
            r"parameter_ranges.drag\[1\] = 0.9 .*\[0, 0.5\]",
        ),
        ({"plant.parameter_ranges": {"drag": 0.01}}, r"plant.parameter_ranges.drag must be a list"),
        ({"plant.parameter_ranges": [1]}, r"plant.parameter_ranges must be a table"),
        ({"twin.model_parameters": {"drag": 2.0}}, r"twin.model_parameters.drag = 2.* \[0, 0.5\]"),
        ({"twin.model_parameters": {"mass": 2.0}}, r"unknown parameter twin.model_parameters.mass"),
        (
            {"twin.model_error_cov": [[1.0, 2.0], [2.0, 1.0]]},
            r"twin.model_error_cov must be positive semi",
        ),
        (
            {"twin.model_error_cov": [[1.0]]},
            r"twin.model_error_cov has shape \(1, 1\), expected \(2, 2\)",
        ),
    ],
)
def test_a_bad_mismatch_config_names_the_field(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config(overrides=overrides)


def test_the_default_draws_drag_per_episode_reproducibly_and_the_twin_keeps_its_model():
    config = load_config()
    low, high = config.plant.parameter_ranges["drag"]
    a, own = TwinEngine(config, "error", 6), streams(range(6))
    a.reset(np.arange(6), own)
    drawn = a.true_parameters["drag"].copy()
    assert ((drawn >= low) & (drawn <= high)).all() and len(np.unique(drawn)) == 6
    assert a.twin.plant.drag == config.twin.model_parameters["drag"]
    np.testing.assert_allclose(
        a.twin.plant.process_noise_cov,
        np.array(config.plant.process_noise_cov) + np.array(config.twin.model_error_cov),
    )
    # The same episode streams, in another batch and order: the same drags.
    b = TwinEngine(config, "error", 3)
    b.reset(np.arange(3), streams([4, 1, 5]))
    np.testing.assert_array_equal(b.true_parameters["drag"], drawn[[4, 1, 5]])
    # A restarted episode draws its own next value; the others keep theirs.
    a.reset(np.array([2]), own[np.array([2])])
    assert a.true_parameters["drag"][2] != drawn[2]
    np.testing.assert_array_equal(np.delete(a.true_parameters["drag"], 2), np.delete(drawn, 2))


def test_the_world_steps_each_episode_with_its_own_drag():
    config = load_config().with_overrides({"plant.process_noise_scale": 1e-9})
    engine = TwinEngine(config, "perfect", 4)
    engine.reset(np.arange(4), streams(range(4)))
    engine.true_state[:] = [[-0.5, 0.05]] * 4
    out = engine.step(np.zeros((4, 1)), streams(range(4)))
    expected = literal_car_velocity(
        [[-0.5, 0.05]] * 4, [0.0] * 4, [0.0015] * 4, [0.0025] * 4, engine.true_parameters["drag"]
    )
    np.testing.assert_allclose(out.info["true_state"][:, 1], expected, atol=1e-9)


def test_without_mismatch_nothing_is_drawn():
    config = load_config(overrides=EXACT)
    engine = TwinEngine(config, "error", 3)
    s = streams(range(3))
    engine.reset(np.arange(3), s)
    assert engine.true_parameters == {} and engine.world.draw_parameters(3, s) == {}
    assert s._uniform.used.tolist() == [1, 1, 1]  # the initial position only
    assert load_config(EXACT_MODEL) == config
