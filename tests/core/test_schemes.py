"""The scheme registry: the paper's five, `all`, `optimal`, `energy`, REVERB with a fixed eta,
and schemes a user registers."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core import schemes
from reverb_twin.core.beliefs import KalmanBelief, LeastSquaresBelief, OracleBelief
from reverb_twin.core.loading import load_config
from reverb_twin.core.scheduling.baselines import cost_schedule
from reverb_twin.core.schemes import PAPER_SCHEMES as SCHEMES
from reverb_twin.envs import TwinEnv
from reverb_twin.reporting.colors import SCHEME_COLORS, scheme_color, set_scheme_color
from reverb_twin.simulation.montecarlo import run_monte_carlo


def two_nearest(prior_cov, network, xi2_bar, max_sensors, rng=None):
    """A user's scheduler: the two SAs nearest the AP."""
    return cost_schedule(prior_cov, network, xi2_bar, min(2, max_sensors), rng)


@pytest.fixture
def registered():
    schemes.register_scheme("two_nearest", two_nearest, requests_accuracy=True)
    yield "two_nearest"
    del schemes.SCHEME_REGISTRY["two_nearest"]


def test_the_paper_schemes_are_registered_with_their_belief():
    ours = {"all", "optimal", "energy", *schemes.ABLATION_SCHEMES}
    assert set(SCHEMES) | ours == set(schemes.SCHEME_REGISTRY)
    assert schemes.scheme_names()[: len(SCHEMES)] == SCHEMES  # the paper's first
    assert schemes.get_scheme("perfect").belief is OracleBelief
    assert schemes.get_scheme("traditional").belief is LeastSquaresBelief
    assert schemes.get_scheme("error").belief is KalmanBelief
    assert [schemes.display_name(s) for s in SCHEMES] == [
        "REVERB",
        "Perfect",
        "Cost-based",
        "Error-based",
        "Traditional",
    ]
    assert len({SCHEME_COLORS[s] for s in SCHEMES}) == len(SCHEMES)
    assert [s for s in SCHEMES if schemes.get_scheme(s).requests_accuracy] == ["reverb"]


def test_a_registered_scheme_runs_in_the_env_and_the_runner(registered):
    env = TwinEnv(registered, load_config())
    check_env(env, skip_render_check=True)  # it has no render modes
    assert env.action_space.shape == (3,)  # force and one eta per feature
    _, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert info["mask"].sum() <= 2
    result = run_monte_carlo(
        registered,
        EnergyPumpingController(registered, load_config()),
        load_config(),
        4,
        progress=False,
    )
    assert all(row["success"] == 1 and row["sensors_per_qi"] <= 2 for row in result.rows)


def test_registration_refuses_bad_input(registered):
    with pytest.raises(ValueError, match="already registered"):
        schemes.register_scheme(registered, two_nearest)
    with pytest.raises(ValueError, match="belief = 'kalman' is not a belief class"):
        schemes.register_scheme("other", two_nearest, belief="kalman")
    with pytest.raises(ValueError, match="plain identifier"):
        schemes.register_scheme("two nearest", two_nearest)
    with pytest.raises(TypeError, match="callable"):
        schemes.register_scheme("other", "not a function")
    with pytest.raises(ValueError, match="scheme 'nope' is unknown"):
        schemes.get_scheme("nope")
    with pytest.raises(TypeError, match="options must be callable"):
        schemes.register_scheme("other", two_nearest, options={"weight": 0.5})


def test_a_scheme_s_colour_is_set_in_reporting_and_the_old_keyword_still_works():
    """The registry holds no colours; ``register_scheme(color=...)`` warns and still colours the
    figures, after the reporting table."""
    assert not hasattr(schemes.get_scheme("reverb"), "color")
    assert [scheme_color(s, i) for i, s in enumerate(("reverb", "mine", "yours"))] == [
        "tab:blue",
        "C1",
        "C2",
    ]
    try:
        with pytest.warns(DeprecationWarning, match="set_scheme_color"):
            schemes.register_scheme("old_style", two_nearest, color="k")
        assert scheme_color("old_style", 3) == "k"
        set_scheme_color("old_style", "#123456")
        assert scheme_color("old_style", 3) == "#123456"  # the reporting table comes first
        with pytest.raises(ValueError, match="not a matplotlib colour"):
            set_scheme_color("old_style", "no such colour")
    finally:
        del schemes.SCHEME_REGISTRY["old_style"]
        SCHEME_COLORS.pop("old_style", None)
        schemes._REGISTERED_COLORS.pop("old_style", None)


@pytest.mark.parametrize("name", ["optimal", "energy"])
def test_optimal_and_energy_run_in_the_env_and_the_runner(name):
    """REVERB's interface (a KalmanBelief, the agent asks for accuracy) with another scheduler.
    Under a controller whose requests the network can meet (eta = 1e3 near the goal), they spend
    less power than REVERB on the same runs. (At eta = 1e5, which no C SAs can meet in about
    40% of the QIs, `optimal` spends more: there it buys the least-ratio set.)"""
    assert schemes.get_scheme(name).belief is KalmanBelief
    assert schemes.get_scheme(name).requests_accuracy
    config = load_config()
    env = TwinEnv(name, config)
    check_env(env, skip_render_check=True)
    assert env.action_space.shape == (3,)  # force and one eta per feature
    power = {}
    for scheme in (name, "reverb"):
        controller = EnergyPumpingController(scheme, config, eta_near_goal=1e3, near_goal=-0.3)
        result = run_monte_carlo(scheme, controller, config, 6, progress=False)
        assert all(row["success"] == 1 for row in result.rows)
        power[scheme] = sum(row["power_sum_w"] for row in result.rows)
    assert power[name] < power["reverb"], power
