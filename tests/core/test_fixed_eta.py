"""REVERB with eta held constant (the ablation of the learned eta): its names, its eta, its
reward, and the errors for a value that is no number or outside [agent.eta_min, agent.eta_max]."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.core import schemes
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.scheduling import voi_schedule
from reverb_twin.core.validation import check_scheme_name

N = 4


def _streams(seed: int = 0) -> EpisodeStreams:
    return EpisodeStreams([np.random.default_rng(seed + i) for i in range(N)])


def _run(scheme: str, actions: np.ndarray, config=None) -> list:
    """Every step of N episodes of ``scheme`` under the given actions (steps, N, action_dim)."""
    engine = TwinEngine(config or load_config(), scheme, N)
    streams = _streams()
    engine.reset(np.arange(N), streams)
    return [engine.step(a, streams) for a in actions]


@pytest.mark.parametrize(
    ("name", "eta", "shown"),
    [
        ("reverb-eta-min", 1.0, "REVERB, eta = eta_min"),
        ("reverb-eta-max", 1e6, "REVERB, eta = eta_max"),
        ("reverb-eta-1e3", 1e3, "REVERB, eta = 1e3"),
        ("reverb-eta-250.5", 250.5, "REVERB, eta = 250.5"),
    ],
)
def test_a_fixed_eta_scheme_is_reverb_whose_agent_gives_the_action_alone(name, eta, shown):
    config = load_config()
    scheme = schemes.get_scheme(name)
    assert scheme.scheduler is voi_schedule and scheme.belief is schemes.KalmanBelief
    assert not scheme.requests_accuracy
    assert scheme.fixed_eta_value(config.agent.eta_min, config.agent.eta_max) == eta
    assert schemes.display_name(name) == shown
    assert schemes.is_scheme(name)
    assert check_scheme_name("--scheme", name) == name
    rng = np.random.default_rng(5)
    steps = _run(name, rng.uniform(-1.0, 1.0, (6, N, 1)))
    for step in steps:
        np.testing.assert_array_equal(step.info["eta"], np.full((N, 2), eta))
        # eq. reward_shaping: a fixed eta pays kappa * mean_k eta every QI, as REVERB's does
        np.testing.assert_array_equal(step.reward, step.env_reward - config.agent.kappa * eta)
        assert (step.info["xi2_bar"] == np.minimum(config.twin.dt_requirement, 1.0 / eta)).all()


def test_eta_min_is_reverb_with_its_eta_output_at_the_bottom_of_the_range():
    """The reference: REVERB whose policy asks for eta = eta_min (u = -1) every QI, on the same
    streams, gives the same schedule, belief and reward, QI by QI."""
    rng = np.random.default_rng(2)
    force = rng.uniform(-1.0, 1.0, (8, N, 1))
    fixed = _run("reverb-eta-min", force)
    learned = _run("reverb", np.concatenate([force, np.full((8, N, 2), -1.0)], axis=2))
    for a, b in zip(fixed, learned, strict=True):
        np.testing.assert_array_equal(a.reward, b.reward)
        for key in ("eta", "mask", "power", "belief_mean", "belief_variance", "true_state"):
            np.testing.assert_array_equal(a.info[key], b.info[key], err_msg=key)


def test_the_ablation_pair_is_registered_and_the_values_are_read_from_their_names():
    assert schemes.ABLATION_SCHEMES == ("reverb-eta-min", "reverb-eta-max")
    assert set(schemes.ABLATION_SCHEMES) <= set(schemes.scheme_names())
    assert "reverb-eta-1e3" not in schemes.scheme_names()  # any value, without a registry entry
    assert schemes.get_scheme("reverb-eta-1e3") is schemes.get_scheme("reverb-eta-1e3")
    assert schemes.REPRODUCE_SCHEMES == (*schemes.PAPER_SCHEMES, "optimal", "energy")


@pytest.mark.parametrize("value", ["abc", "", "0", "-5", "inf", "nan", "1e3x"])
def test_a_value_that_is_no_positive_number_is_refused_in_one_line(value):
    name = f"reverb-eta-{value}"
    with pytest.raises(ValueError, match=r"\[agent\.eta_min, agent\.eta_max\]") as err:
        schemes.get_scheme(name)
    assert "\n" not in str(err.value) and repr(name) in str(err.value)
    assert not schemes.is_scheme(name)
    with pytest.raises(ConfigError, match=r"^--scheme: scheme 'reverb-eta-"):
        check_scheme_name("--scheme", name)


@pytest.mark.parametrize("value", ["1e7", "0.5"])
def test_a_value_outside_the_agents_range_is_refused_where_the_config_is_known(value):
    name = f"reverb-eta-{value}"
    assert schemes.is_scheme(name)  # well formed: only the config knows the range
    expected = r"allowed \[agent\.eta_min, agent\.eta_max\] = \[1, 1e\+06\]"
    with pytest.raises(ConfigError, match=rf"scheme '{name}' holds eta at .*{expected}"):
        TwinEngine(load_config(), name, 1)
    with pytest.raises(ConfigError, match=rf"ppo\.select_schemes\[0\] '{name}'.*{expected}"):
        load_config(overrides={"ppo.select_schemes": [name]})
    with pytest.raises(ConfigError, match=rf"ppo\.scheme_timesteps\.{name} '{name}'"):
        load_config(overrides={"ppo.scheme_timesteps": {name: 1000}})
    # a wider range admits it
    wide = load_config(overrides={"agent.eta_min": 0.1, "agent.eta_max": 1e8})
    assert TwinEngine(wide, name, 1).twin.fixed_eta == float(value)


def test_fixed_eta_schemes_are_accepted_in_the_config_and_an_unknown_name_still_refused():
    config = load_config(
        overrides={
            "ppo.scheme_timesteps": {"reverb-eta-max": 5000, "reverb-eta-1e3": 6000},
            "ppo.select_schemes": ["reverb-eta-min"],
        }
    )
    assert config.ppo.timesteps_for("reverb-eta-1e3") == 6000
    with pytest.raises(ConfigError, match=r"unknown scheme ppo\.scheme_timesteps\.nope"):
        load_config(overrides={"ppo.scheme_timesteps": {"nope": 5000}})
    with pytest.raises(ValueError, match=r"allowed .*energy, reverb-eta-min, .*reverb-eta-<value>"):
        schemes.get_scheme("nope")
