"""The scheduler contract, enforced by the twin (issue 18): a registered scheduler that picks more
than C SAs, names SAs over channel.max_power_w, or gives a posterior that is not symmetric PSD is
refused with a ValueError naming the scheme, and the twin's belief is left as it was."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.core import schemes
from reverb_twin.core.loading import load_config
from reverb_twin.core.scheduling import Schedule, voi_schedule
from reverb_twin.core.twin import DigitalTwin
from reverb_twin.core.world import World

B = 3


def every_sa(prior_cov, network, xi2_bar, max_sensors, rng):
    """All M SAs, whatever C (the bad scheduler of the issue)."""
    mask = np.ones((len(prior_cov), network.n_sensors), dtype=bool)
    order = np.tile(np.arange(network.n_sensors), (len(prior_cov), 1))
    return Schedule(mask, order, prior_cov=prior_cov, network=network)


def whole_network(prior_cov, network, xi2_bar, max_sensors, rng):
    """The nearest SA by the whole default network's indices, ignoring the network it is shown."""
    m = load_config().network.n_sensors
    mask = np.zeros((len(prior_cov), m), dtype=bool)
    mask[:, 0] = True
    return Schedule(mask, np.zeros((len(prior_cov), 1), np.int64), prior_cov=prior_cov)


def bad_posterior(prior_cov, network, xi2_bar, max_sensors, rng):
    """REVERB's choice with a posterior of negative variance."""
    chosen = voi_schedule(prior_cov, network, xi2_bar, max_sensors, rng)
    return Schedule(chosen.mask, chosen.order, -chosen.posterior, prior_cov, network)


def not_a_schedule(prior_cov, network, xi2_bar, max_sensors, rng):
    return [[True] * network.n_sensors] * len(prior_cov)


@pytest.fixture
def registered():
    names = []

    def register(name, scheduler):
        schemes.register_scheme(name, scheduler)
        names.append(name)
        return name

    yield register
    for name in names:
        del schemes.SCHEME_REGISTRY[name]


def _step(twin: DigitalTwin):
    state = np.tile([-0.5, 0.0], (B, 1))
    rng = np.random.default_rng(0)
    observer = World(twin.plant, twin.network).observer(state, rng)
    return twin.step(np.zeros(B), None, observer, rng)


def _assert_refused(twin: DigitalTwin, message: str) -> None:
    mean, cov = twin.mean.copy(), twin.cov.copy()
    with pytest.raises(ValueError, match=message):
        _step(twin)
    np.testing.assert_array_equal(twin.mean, mean)
    np.testing.assert_array_equal(twin.cov, cov)
    np.testing.assert_array_equal(twin.qi, 0)


def test_a_schedule_of_all_29_sas_with_c_10_is_refused_naming_the_scheme(registered):
    config = load_config()
    assert (config.network.n_sensors, config.twin.max_sensors) == (29, 10)
    twin = DigitalTwin(config, registered("every_sa", every_sa), batch_size=B)
    _assert_refused(
        twin,
        r"^scheme 'every_sa'.s scheduler broke the scheduler contract: it scheduled 29 SAs in "
        r"a QI, more than C = 10 \(twin.max_sensors\)$",
    )


def test_a_schedule_naming_sas_over_the_power_limit_is_refused(registered):
    config = load_config(overrides={"channel.max_power_w": 0.02})
    twin = DigitalTwin(config, registered("whole_network", whole_network), batch_size=B)
    assert not twin.schedulable.all()
    n = int(twin.schedulable.sum())
    _assert_refused(
        twin,
        rf"^scheme 'whole_network'.s scheduler broke the scheduler contract: it must return a "
        rf"Schedule of mask \(B, M\) = \({B}, {n}\)$",
    )


def test_every_sa_under_the_power_limit_is_refused_too(registered):
    """Under a power limit the scheduler is shown the schedulable SAs only: all of them is
    still more than C when more than C are schedulable."""
    config = load_config(overrides={"channel.max_power_w": 0.02})
    twin = DigitalTwin(config, registered("every_sa", every_sa), batch_size=B)
    assert twin.schedulable.sum() > config.twin.max_sensors
    _assert_refused(twin, r"^scheme 'every_sa'.s scheduler broke .* more than C = 10")


def test_the_power_check_names_the_sa(registered, monkeypatch):
    """The twin's check itself, given a whole-network schedule that names an SA over the limit."""
    config = load_config(overrides={"channel.max_power_w": 0.02})
    twin = DigitalTwin(config, "reverb", batch_size=B)
    over = int(np.flatnonzero(~twin.schedulable)[0])
    mask = np.zeros((B, twin.network.n_sensors), dtype=bool)
    mask[:, over] = True
    with pytest.raises(ValueError, match=rf"^scheme 'reverb'.s .* it scheduled SA {over}, whose"):
        twin._check_schedule(Schedule(mask, np.full((B, 10), -1)), (B, 2, 2))


def test_a_posterior_that_is_not_psd_is_refused(registered):
    twin = DigitalTwin(load_config(), registered("bad_posterior", bad_posterior), batch_size=B)
    _assert_refused(twin, r"^scheme 'bad_posterior'.s .*: posterior must be positive semi-definite")


def test_a_scheduler_that_returns_no_schedule_is_refused(registered):
    twin = DigitalTwin(load_config(), registered("not_a_schedule", not_a_schedule), batch_size=B)
    _assert_refused(twin, r"^scheme 'not_a_schedule'.s .*: it must return a Schedule of mask")


@pytest.mark.parametrize("scheme", ["reverb", "cost", "error", "all", "perfect", "traditional"])
def test_the_shipped_schemes_keep_the_contract(scheme):
    assert _step(DigitalTwin(load_config(), scheme, batch_size=B)).mask.shape == (B, 29)


def test_an_empty_index_is_refused():
    twin = DigitalTwin(load_config(), "reverb", batch_size=B)
    with pytest.raises(ValueError, match=r"^index must name at least one episode, got none$"):
        twin.step(np.zeros(0), None, lambda mask, exact: None, np.random.default_rng(0), index=[])
