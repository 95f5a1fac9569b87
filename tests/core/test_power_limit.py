"""channel.max_power_w: an SA whose Lemma 1 power exceeds it is never scheduled, by any scheme,
and the QIs whose requirement is then not met are counted."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import qi
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import noisy_step
from reverb_twin.core.scheduling.base import meets_requirement
from reverb_twin.core.scheduling.voi import voi_schedule
from reverb_twin.core.schemes import scheme_names
from reverb_twin.core.twin import DigitalTwin

B = 16
LIMIT = 0.006  # W: under the default channel, 10 of the 20 SAs need less (those within ~13 m)


def _run(config, scheme: str, steps: int = 25, seed: int = 0):
    """A closed loop (as tests/test_twin.py): a bang-bang force, random eta, one seed."""
    world, twin_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    twin = DigitalTwin(config, scheme, batch_size=B)
    state = twin.plant.initial_state(B, world)
    twin.reset(exact_state=state)
    force, outs = np.zeros(B), []
    lo, hi = np.log(config.agent.eta_min), np.log(config.agent.eta_max)
    for _ in range(steps):
        state = noisy_step(twin.plant, state, force, world)
        eta = np.exp(world.uniform(lo, hi, (B, 2)))
        outs.append(qi(twin, state, force, eta, twin_rng))
        force = np.where(outs[-1].mean[:, 1] >= 0, 1.0, -1.0)
    return twin, outs


@pytest.mark.parametrize("scheme", scheme_names())
def test_no_scheme_schedules_an_sa_above_the_limit(scheme):
    config = load_config(overrides={"channel.max_power_w": LIMIT})
    twin, outs = _run(config, scheme)
    too_costly = twin.sensor_power > LIMIT
    assert too_costly.any() and not too_costly.all()
    np.testing.assert_array_equal(twin.schedulable, ~too_costly)
    for out in outs:
        assert not out.mask[:, too_costly].any()
        assert out.order.shape == (B, config.twin.max_sensors)
        chosen = out.order[out.order >= 0]
        assert not too_costly[chosen].any()
        np.testing.assert_allclose(out.power, out.mask @ twin.sensor_power, rtol=1e-14)
        np.testing.assert_array_equal(out.requirement_met, meets_requirement(out.cov, out.xi2_bar))
    if scheme not in ("perfect",):
        assert sum(out.mask.sum() for out in outs) > 0  # the test is not vacuous


def test_the_limit_schedules_as_if_the_costly_sas_were_not_there():
    """REVERB under the limit chooses what Algorithm 1 chooses on the network without them."""
    config = load_config(overrides={"channel.max_power_w": LIMIT})
    twin = DigitalTwin(config, "reverb", batch_size=B)
    rng = np.random.default_rng(3)
    prior = np.tile(np.diag([3e-3, 1e-6]), (B, 1, 1)) * rng.uniform(0.1, 10.0, (B, 1, 1))
    xi2_bar = np.tile(config.twin.dt_requirement, (B, 1)) * rng.uniform(0.001, 1.0, (B, 1))
    got = twin.schedule(prior, xi2_bar, rng)
    index = np.flatnonzero(twin.schedulable)
    alone = voi_schedule(prior, twin.network.subset(index), xi2_bar, 10)
    np.testing.assert_array_equal(got.mask[:, index], alone.mask)
    np.testing.assert_array_equal(got.order, np.where(alone.order >= 0, index[alone.order], -1))
    np.testing.assert_array_equal(got.posterior, alone.posterior)


def test_a_limit_above_every_power_changes_nothing_and_the_limit_costs_accuracy():
    base = load_config()
    free = [(o.mask, o.power, o.cov) for o in _run(base, "reverb")[1]]
    high = load_config(overrides={"channel.max_power_w": 1.0})
    for (mask, power, cov), out in zip(free, _run(high, "reverb")[1], strict=True):
        np.testing.assert_array_equal(out.mask, mask)
        np.testing.assert_array_equal(out.power, power)
        np.testing.assert_array_equal(out.cov, cov)
    # A tight limit: fewer QIs meet the requirement (the count the report needs), less power.
    tight = load_config(overrides={"channel.max_power_w": 0.003})
    _, limited = _run(tight, "optimal", steps=40)
    _, unlimited = _run(base, "optimal", steps=40)
    met = [sum(int(o.requirement_met.sum()) for o in outs) for outs in (limited, unlimited)]
    assert met[0] < met[1], met
    assert sum(o.power.sum() for o in limited) < sum(o.power.sum() for o in unlimited)


def test_a_limit_that_leaves_no_sa_or_starves_a_belief_is_refused():
    with pytest.raises(ValueError, match=r"channel\.max_power_w = 0\.0001 W is below every SA"):
        DigitalTwin(load_config(overrides={"channel.max_power_w": 1e-4}), "reverb")
    # At 0.7 mW only the nearest SA (3.2 m, a velocity SA at 0.29 mW; the next needs 1.3 mW)
    # may report: Traditional's least squares needs every feature, a filter does not.
    config = load_config(overrides={"channel.max_power_w": 7e-4})
    assert DigitalTwin(config, "reverb").schedulable.sum() == 1
    m = config.network.n_sensors
    with pytest.raises(ValueError, match=rf"channel\.max_power_w = 0\.0007 W leaves 1 of {m} SAs"):
        DigitalTwin(config, "traditional")


def test_the_config_field():
    assert load_config().channel.max_power_w is None  # the paper: no limit
    assert load_config(overrides={"channel.max_power_w": float("inf")}).channel.max_power_w is None
    assert load_config(overrides={"channel.max_power_w": 0.5}).channel.max_power_w == 0.5
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match=r"channel\.max_power_w"):
            load_config(overrides={"channel.max_power_w": bad})
