"""Algorithm 1 against a plain per-episode loop, its invariants, and the baseline schedulers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import linalg, stats

from conftest import correlated_network
from reverb_twin.core import scheduling
from reverb_twin.core.loading import load_config
from reverb_twin.core.radio.sensors import SensorNetwork, random_network
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.scheduling.voi import voi_schedule
from reverb_twin.core.schemes import SCHEME_REGISTRY, get_scheme


# --------------------------------------------------------------------------------------------
# The reference: Algorithm 1 as docs/design.md states it, one episode at a time, in plain Python.
# --------------------------------------------------------------------------------------------
def one_shot_posterior(prior, net: SensorNetwork, chosen) -> np.ndarray:
    """The posterior covariance of one update with the stacked H and block-diagonal C_w of
    ``chosen``: K = P H^T (H P H^T + R)^-1, Joseph form."""
    if len(chosen) == 0:
        return prior.copy()
    H = np.concatenate([net.H[m] for m in chosen])
    R = linalg.block_diag(*[net.noise_cov[m] for m in chosen])
    gain = prior @ H.T @ np.linalg.inv(H @ prior @ H.T + R)
    i_kh = np.eye(len(prior)) - gain @ H
    post = i_kh @ prior @ i_kh.T + gain @ R @ gain.T
    return 0.5 * (post + post.T)


def reference_voi(prior, net: SensorNetwork, xi2_bar, c) -> tuple[list[int], np.ndarray]:
    """Algorithm 1, literally: the chosen SAs in order of choice, and the posterior."""
    n_sa, k = net.n_sensors, net.state_dim
    satisfied = lambda cov: all(cov[j, j] <= xi2_bar[j] for j in range(k))  # noqa: E731
    if satisfied(prior):
        return [], prior.copy()
    chosen: list[int] = []
    post = prior
    while True:
        available = [m for m in range(n_sa) if m not in chosen]
        features = [j for j in range(k) if any(net.measures[m, j] for m in available)]
        if not features:
            break
        best = max(post[j, j] / xi2_bar[j] for j in features)
        k_star = next(j for j in features if post[j, j] / xi2_bar[j] == best)  # ties: lowest k
        candidates = [m for m in available if net.measures[m, k_star]]
        m_star = min(candidates, key=lambda m: (net.feature_variance[m, k_star], m))
        chosen.append(m_star)
        post = one_shot_posterior(prior, net, chosen)
        if len(chosen) == c or satisfied(post):
            break
    return chosen, post


# --------------------------------------------------------------------------------------------
# Random cases
# --------------------------------------------------------------------------------------------
def tie_network(rng: np.random.Generator) -> SensorNetwork:
    """12 scalar SAs whose noise levels repeat, so that the lower-index tie rule decides."""
    features = np.repeat([0, 1], 6)
    H = np.zeros((12, 1, 2))
    H[np.arange(12), 0, features] = 1.0
    std = np.where(features == 0, rng.choice([0.01, 0.03], 12), rng.choice([0.001, 0.003], 12))
    return SensorNetwork(H=H, noise_cov=(std**2)[:, None, None], distance=rng.uniform(1, 20, 12))


def mixed_network() -> SensorNetwork:
    """5 scalar SAs, some measuring both features, with an error-variance tie across them."""
    H = np.array([[[1.0, 0.0]], [[0.0, 1.0]], [[1.0, 1.0]], [[1.0, -0.5]], [[0.5, 0.0]]])
    var = np.array([1e-2, 1e-4, 2e-3, 1e-3, 2.5e-3])  # SA 4 ties SA 0 on position: 0.01
    return SensorNetwork(H=H, noise_cov=var[:, None, None], distance=np.arange(1.0, 6.0))


def three_feature_network(rng: np.random.Generator) -> SensorNetwork:
    """K = 3, D = 2, correlated noise; feature 2 is measured by SA 0 only."""
    net = correlated_network(rng, 7, k=3, d=2)
    H = net.H.copy()
    H[1:, :, 2] = 0.0
    return SensorNetwork(H=H, noise_cov=net.noise_cov, distance=net.distance)


def shared_network(rng: np.random.Generator) -> SensorNetwork:
    """8 scalar SAs that each measure both features, in 3 noise levels: a pick for one feature
    takes an SA from the other's ranking too, and any C >= 8 takes them all."""
    H = np.concatenate([np.ones((8, 1, 1)), rng.choice([-1.0, 0.5, 2.0], (8, 1, 1))], axis=2)
    var = rng.choice([1e-3, 4e-3, 1e-2], 8)
    return SensorNetwork(H=H, noise_cov=var[:, None, None], distance=rng.uniform(1, 20, 8))


NETWORKS = {
    "default": lambda rng: random_network(load_config()),
    "shared": shared_network,
    "ties": tie_network,
    "mixed": lambda rng: mixed_network(),
    "two_row": lambda rng: correlated_network(rng, 6, k=2, d=2),
    "three_features": three_feature_network,
}


def random_episodes(rng: np.random.Generator, b: int, k: int, spread: float = 3.0):
    """Priors whose variances sit from 10x below to 10^spread above a random requirement
    xi2_bar (log-uniform in [1e-6, 1e-2]), with random correlations."""
    xi2_bar = np.exp(rng.uniform(np.log(1e-6), np.log(1e-2), (b, k)))
    std = np.sqrt(xi2_bar * 10.0 ** rng.uniform(-1.0, spread, (b, k)))
    a = rng.standard_normal((b, k, k + 1))
    corr = a @ a.swapaxes(1, 2)
    norm = np.sqrt(np.diagonal(corr, axis1=1, axis2=2))
    corr = corr / norm[:, :, None] / norm[:, None, :]
    prior = std[:, :, None] * corr * std[:, None, :]
    return 0.5 * (prior + prior.swapaxes(1, 2)), xi2_bar


def _check_against_reference(net, prior, xi2_bar, c) -> np.ndarray:
    got = voi_schedule(prior, net, xi2_bar, c)
    sizes = np.empty(len(prior), dtype=int)
    for b in range(len(prior)):
        chosen, post = reference_voi(prior[b], net, xi2_bar[b], c)
        sizes[b] = len(chosen)
        order = np.full(c, -1)
        order[: len(chosen)] = chosen
        np.testing.assert_array_equal(got.order[b], order, err_msg=f"episode {b}")
        np.testing.assert_array_equal(np.flatnonzero(got.mask[b]), sorted(chosen))
        scale = np.max(np.abs(post))
        np.testing.assert_allclose(got.posterior[b], post, rtol=0, atol=1e-9 * scale)
    return sizes


@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_vectorized_algorithm_1_equals_the_literal_loop(name):
    rng = np.random.default_rng(sum(map(ord, name)))
    net = NETWORKS[name](rng)
    counts = {}
    for c in (1, 2, 3, 5, 10, 25):
        prior, xi2_bar = random_episodes(rng, 340, net.state_dim)
        sizes = _check_against_reference(net, prior, xi2_bar, c)
        counts[c] = np.bincount(sizes, minlength=min(c, net.n_sensors) + 1)
    # The cases span the whole range: nobody, some, and the full C (or all M).
    for c, count in counts.items():
        top = min(c, net.n_sensors)
        assert count[0] > 0 and count[top] > 0, (c, count)
        if top >= 3:
            assert count[1:top].sum() > 0, (c, count)


def test_ties_go_to_the_lower_index():
    net = mixed_network()
    prior = np.diag([1.0, 1e-9])[None]  # only position needs readings
    got = voi_schedule(prior, net, np.array([[1e-9, 1.0]]), 25)
    # Position error variances: SA 3 (1e-3), 2 (2e-3), then SAs 0 and 4 tie at 1e-2 -> 0 first.
    # SA 1 measures velocity only; velocity is satisfied, but the stop rule needs every feature
    # satisfied, and with position out of SAs, velocity is the only feature left to take.
    np.testing.assert_array_equal(got.order[0, :5], [3, 2, 0, 4, 1])


# --------------------------------------------------------------------------------------------
# Invariants (hypothesis)
# --------------------------------------------------------------------------------------------
@given(
    seed=st.integers(0, 2**32 - 1),
    batch=st.integers(1, 40),
    c=st.integers(1, 25),
    name=st.sampled_from(sorted(NETWORKS)),
    spread=st.sampled_from([-1.0, 1.0, 3.0, 6.0]),
)
def test_algorithm_1_invariants(seed, batch, c, name, spread):
    rng = np.random.default_rng(seed)
    net = NETWORKS[name](rng)
    prior, xi2_bar = random_episodes(rng, batch, net.state_dim, spread)
    got = voi_schedule(prior, net, xi2_bar, c)
    assert got.mask.shape == (batch, net.n_sensors) and got.order.shape == (batch, c)
    any_feature = net.measures.any(axis=1)
    for b in range(batch):
        chosen = got.order[b][got.order[b] >= 0]
        n = len(chosen)
        assert n <= c and len(set(chosen.tolist())) == n  # at most C, all distinct
        np.testing.assert_array_equal(got.order[b, n:], -1)  # -1 padding after the chosen
        np.testing.assert_array_equal(np.flatnonzero(got.mask[b]), np.sort(chosen))
        post = got.posterior[b]
        np.testing.assert_allclose(
            post, one_shot_posterior(prior[b], net, chosen), rtol=0, atol=1e-9 * np.abs(post).max()
        )
        satisfied = np.all(np.diag(post) <= xi2_bar[b])
        if np.all(np.diag(prior[b]) <= xi2_bar[b]):
            assert n == 0
            np.testing.assert_array_equal(post, prior[b])  # the prior itself, untouched
            continue
        assert n >= 1
        # Stop rule: capacity reached, or all satisfied, or nobody left who measures anything.
        exhausted = not np.any(any_feature & ~got.mask[b])
        assert n == c or satisfied or exhausted
        # And it did not stop late: before the last pick the requirement was still unmet.
        before = one_shot_posterior(prior[b], net, chosen[:-1])
        assert not np.all(np.diag(before) <= xi2_bar[b])


def test_satisfied_prior_schedules_nobody(network):
    prior = np.tile(np.diag([1e-4, 1e-6]), (3, 1, 1))
    xi2_bar = np.tile([1e-3, 1e-5], (3, 1))
    got = voi_schedule(prior, network, xi2_bar, 10)
    assert not got.mask.any() and np.all(got.order == -1)
    np.testing.assert_array_equal(got.posterior, prior)


# --------------------------------------------------------------------------------------------
# Baselines
# --------------------------------------------------------------------------------------------
@pytest.fixture
def episodes(network):
    return random_episodes(np.random.default_rng(31), 200, 2)


@pytest.mark.parametrize("c", [1, 10, 25])
def test_cost_schedules_the_c_nearest(network, episodes, c):
    prior, xi2_bar = episodes
    got = scheduling.cost_schedule(prior, network, xi2_bar, c)
    m = network.n_sensors
    nearest = sorted(range(m), key=lambda i: network.distance[i])[: min(c, m)]
    for b in range(len(prior)):
        assert got.order[b][got.order[b] >= 0].tolist() == nearest
        assert set(np.flatnonzero(got.mask[b])) == set(nearest)
    np.testing.assert_allclose(
        got.posterior[0], one_shot_posterior(prior[0], network, nearest), atol=1e-9 * prior.max()
    )


@pytest.mark.parametrize("c", [1, 10, 25])
def test_error_schedules_the_c_least_relative_error_variances(network, episodes, c):
    prior, xi2_bar = episodes
    got = scheduling.error_schedule(prior, network, xi2_bar, c)
    var = network.feature_variance
    for b in range(len(prior)):
        m = network.n_sensors
        score = [min(var[i, j] / xi2_bar[b, j] for j in range(2)) for i in range(m)]
        best = sorted(range(m), key=lambda i: (score[i], i))[: min(c, m)]
        assert got.order[b][got.order[b] >= 0].tolist() == best
        assert set(np.flatnonzero(got.mask[b])) == set(best)
        if b < 5:
            np.testing.assert_allclose(
                got.posterior[b],
                one_shot_posterior(prior[b], network, best),
                atol=1e-9 * np.abs(prior[b]).max(),
            )


@pytest.mark.parametrize("c", [1, 10, 25])
def test_all_schedules_the_first_c(network, episodes, c):
    prior, xi2_bar = episodes
    got = scheduling.all_schedule(prior, network, xi2_bar, c)
    n = min(c, network.n_sensors)
    np.testing.assert_array_equal(got.order[:, :n], np.tile(np.arange(n), (len(prior), 1)))
    np.testing.assert_array_equal(got.order[:, n:], -1)
    assert np.all(got.mask.sum(axis=1) == n) and got.mask[:, :n].all()


def test_perfect_schedules_nobody(network, episodes):
    prior, xi2_bar = episodes
    got = scheduling.perfect_schedule(prior, network, xi2_bar, 10)
    assert not got.mask.any() and np.all(got.order == -1)
    np.testing.assert_array_equal(got.posterior, prior)


def test_traditional_picks_one_sa_per_feature_uniformly(network):
    b = 20_000
    prior, xi2_bar = random_episodes(np.random.default_rng(32), b, 2)
    got = scheduling.traditional_schedule(prior, network, xi2_bar, 10, np.random.default_rng(33))
    assert np.all(got.mask.sum(axis=1) == 2)
    np.testing.assert_array_equal(got.order[:, 2:], -1)
    for k in range(2):
        pick = got.order[:, k]
        assert np.all(network.measures[pick, k])  # one SA that measures feature k
        np.testing.assert_array_equal(got.mask[np.arange(b), pick], True)
        members = np.flatnonzero(network.measures[:, k])
        counts = np.array([(pick == m).sum() for m in members])
        assert stats.chisquare(counts).pvalue > 1e-3  # uniform among them
    post = one_shot_posterior(prior[0], network, got.order[0, :2])
    np.testing.assert_allclose(got.posterior[0], post, atol=1e-9 * np.abs(prior[0]).max())
    with pytest.raises(ValueError, match="pass rng"):
        scheduling.traditional_schedule(prior, network, xi2_bar, 10)
    # C = 1 caps it to the first feature.
    one = scheduling.traditional_schedule(prior, network, xi2_bar, 1, np.random.default_rng(0))
    assert np.all(one.mask.sum(axis=1) == 1) and np.all(network.measures[one.order[:, 0], 0])


def test_traditional_per_episode_streams_match_each_episode_alone(network, episodes):
    prior, xi2_bar = episodes
    streams = EpisodeStreams([np.random.default_rng(s) for s in range(5)])
    batch = scheduling.traditional_schedule(prior[:5], network, xi2_bar[:5], 10, streams)
    for s in range(5):
        alone = scheduling.traditional_schedule(
            prior[s : s + 1],
            network,
            xi2_bar[s : s + 1],
            10,
            EpisodeStreams([np.random.default_rng(s)]),
        )
        np.testing.assert_array_equal(batch.order[s], alone.order[0])


def test_scheduler_lookup_and_bad_inputs(network, episodes):
    prior, xi2_bar = episodes
    for name in ("reverb", "cost", "error", "traditional", "perfect", "all"):
        assert callable(get_scheme(name).scheduler)
    assert get_scheme("reverb").scheduler is voi_schedule
    with pytest.raises(ValueError, match=r"scheme 'greedy' is unknown: allowed reverb, "):
        get_scheme("greedy")
    for name in ("reverb", "cost", "error", "perfect", "all"):
        scheduler = get_scheme(name).scheduler
        with pytest.raises(ValueError, match=r"max_sensors \(C\) = 0 is out of range"):
            scheduler(prior, network, xi2_bar, 0)
        with pytest.raises(ValueError, match=r"prior_cov must have shape"):
            scheduler(prior[:, :1, :1], network, xi2_bar, 3)
        with pytest.raises(ValueError, match=r"xi2_bar must be positive"):
            scheduler(prior, network, np.zeros_like(xi2_bar), 3)


@pytest.mark.parametrize("batch", [1, 7])
@pytest.mark.parametrize("name", sorted(SCHEME_REGISTRY))
def test_schedulers_leave_their_inputs_unchanged(name, batch):
    """A B = 1 batch moved to batch-last is already contiguous, so a careless kernel would
    write the posterior into the caller's prior."""
    rng = np.random.default_rng(11)
    net = random_network(load_config())
    prior, xi2_bar = random_episodes(rng, batch, net.state_dim)
    prior_before, xi2_before = prior.copy(), xi2_bar.copy()
    schedule = get_scheme(name).scheduler(prior, net, xi2_bar, 10, np.random.default_rng(0))
    _ = schedule.posterior
    np.testing.assert_array_equal(prior, prior_before)
    np.testing.assert_array_equal(xi2_bar, xi2_before)
