"""The energy scheme: its greedy step against a plain per-episode loop over the objective of
eq. scheduling_problema, its alpha = 0 and alpha = 1 limits, and its weight from the config."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import correlated_network
from reverb_twin.core.loading import load_config
from reverb_twin.core.radio.sensors import SensorNetwork, random_network
from reverb_twin.core.scheduling.energy import energy_schedule
from reverb_twin.core.schemes import get_scheme
from reverb_twin.core.twin import DigitalTwin
from test_scheduling import one_shot_posterior, random_episodes


def objective(prior, net: SensorNetwork, xi2_bar, chosen, alpha) -> float:
    """f(Q) of eq. scheduling_problema as the energy module reads it, from the one-shot posterior
    of ``chosen``: (1 - alpha) sum_k max(Psi_kk / xi_k - 1, 0) + alpha sum p_m / mean p."""
    post = one_shot_posterior(prior, net, list(chosen))
    excess = np.maximum(np.diag(post) / xi2_bar - 1.0, 0.0).sum()
    power = net.power_w[list(chosen)].sum() / net.power_w.mean()
    return (1.0 - alpha) * excess + alpha * power


def reference_greedy(prior, net, xi2_bar, c, alpha) -> list[int]:
    """Add the SA whose addition gives the least f (ties to the lower index) while that lowers
    f, at most c SAs."""
    chosen: list[int] = []
    value = objective(prior, net, xi2_bar, chosen, alpha)
    while len(chosen) < min(c, net.n_sensors):
        trials = [
            (objective(prior, net, xi2_bar, [*chosen, m], alpha), m)
            for m in range(net.n_sensors)
            if m not in chosen
        ]
        best, m = min(trials)
        if not best < value:
            break
        chosen.append(m)
        value = best
    return chosen


def networks():
    rng = np.random.default_rng(5)
    default = random_network(load_config())
    dense = correlated_network(rng, 6, k=2, d=2)
    return {
        "default": default,
        "dense": dense.with_power(rng.uniform(0.001, 0.02, dense.n_sensors)),
    }


@pytest.mark.parametrize("name", ["default", "dense"])
@pytest.mark.parametrize("alpha", [0.0, 0.05, 0.2, 0.6])
def test_the_greedy_equals_the_plain_loop(name, alpha):
    net = networks()[name]
    rng = np.random.default_rng(int(alpha * 100) + len(name))
    prior, xi2_bar = random_episodes(rng, 40, 2)
    for c in (1, 3, 10):
        got = energy_schedule(prior, net, xi2_bar, c, weight=alpha)
        sizes = []
        for b in range(len(prior)):
            chosen = reference_greedy(prior[b], net, xi2_bar[b], c, alpha)
            sizes.append(len(chosen))
            order = np.full(c, -1)
            order[: len(chosen)] = chosen
            np.testing.assert_array_equal(got.order[b], order, err_msg=f"{name} {c} {b}")
            np.testing.assert_array_equal(np.flatnonzero(got.mask[b]), sorted(chosen))
            post = one_shot_posterior(prior[b], net, chosen)
            np.testing.assert_allclose(got.posterior[b], post, rtol=0, atol=1e-9 * abs(post).max())
        assert max(sizes) > 0  # some episodes do schedule, so the comparison is not vacuous


@pytest.mark.parametrize("alpha", [0.0, 0.2, 0.9])
def test_the_objective_falls_at_every_step(network, alpha):
    prior, xi2_bar = random_episodes(np.random.default_rng(7), 100, 2)
    got = energy_schedule(prior, network, xi2_bar, 10, weight=alpha)
    steps = 0
    for b in range(len(prior)):
        chosen = got.order[b][got.order[b] >= 0].tolist()
        values = [objective(prior[b], network, xi2_bar[b], chosen[:i], alpha) for i in range(11)]
        values = values[: len(chosen) + 1]
        assert np.all(np.diff(values) < 0), (b, values)
        steps += len(chosen)
    assert steps > 0


def test_alpha_one_schedules_nobody_and_alpha_zero_meets_what_it_can(low_noise_cfg):
    # 0.1's quiet SAs, with which 10 of them meet most of these random requirements (under the
    # default's noisier SAs, a third); the default network is covered by the tests above.
    network = random_network(low_noise_cfg)
    prior, xi2_bar = random_episodes(np.random.default_rng(8), 200, 2)
    nobody = energy_schedule(prior, network, xi2_bar, 10, weight=1.0)
    assert not nobody.mask.any()
    np.testing.assert_array_equal(nobody.posterior, prior)
    # alpha = 0: only accuracy counts. It stops once the requirement is met, at C, or when no
    # SA lowers the excess; and it never adds an SA after the requirement is met.
    got = energy_schedule(prior, network, xi2_bar, 10, weight=0.0)
    met = np.all(np.diagonal(got.posterior, axis1=1, axis2=2) <= xi2_bar, axis=1)
    for b in range(len(prior)):
        chosen = got.order[b][got.order[b] >= 0].tolist()
        if chosen:
            before = one_shot_posterior(prior[b], network, chosen[:-1])
            assert not np.all(np.diag(before) <= xi2_bar[b])
        if not met[b] and len(chosen) < 10:  # stopped early: no SA lowers the excess
            best = reference_greedy(prior[b], network, xi2_bar[b], 10, 0.0)
            assert best == chosen
    assert met.mean() > 0.5 and not met.all()


def test_the_weight_comes_from_the_config():
    cfg = load_config(overrides={"twin.energy_weight": 1.0})
    twin = DigitalTwin(cfg, "energy", batch_size=4)
    prior = np.tile(np.diag([1.0, 1.0]), (4, 1, 1))
    xi2_bar = np.tile([1e-3, 1e-5], (4, 1))
    assert not twin.scheduler(prior, twin.network, xi2_bar, 10).mask.any()
    accurate = DigitalTwin(load_config(overrides={"twin.energy_weight": 0.0}), "energy")
    assert accurate.scheduler(prior, accurate.network, xi2_bar, 10).mask.any(axis=1).all()
    assert get_scheme("energy").requests_accuracy


def test_bad_weights_and_networks_without_power_are_refused(network):
    prior, xi2_bar = random_episodes(np.random.default_rng(9), 3, 2)
    for weight in (-0.1, 1.5):
        with pytest.raises(ValueError, match=r"twin\.energy_weight\) = .*allowed \[0, 1\]"):
            energy_schedule(prior, network, xi2_bar, 10, weight=weight)
    bare = SensorNetwork(network.H, network.noise_cov, network.distance)
    with pytest.raises(ValueError, match=r"network\.power_w"):
        energy_schedule(prior, bare, xi2_bar, 10)
