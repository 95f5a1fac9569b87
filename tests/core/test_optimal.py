"""The exact minimum-power scheduler against a brute force over every subset, and against
Algorithm 1 on the same cases."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.core.loading import load_config
from reverb_twin.core.radio.sensors import SensorNetwork, random_network
from reverb_twin.core.scheduling import optimal
from reverb_twin.core.scheduling.base import meets_requirement
from reverb_twin.core.scheduling.optimal import TIE_RTOL, optimal_schedule
from reverb_twin.core.scheduling.voi import voi_schedule

EPISODES = 8  # per random network and C
GROUPS = 260  # 2080 cases


# --------------------------------------------------------------------------------------------
# The reference: every subset at once, with numpy
# --------------------------------------------------------------------------------------------
def subset_posteriors(prior: np.ndarray, net: SensorNetwork):
    """Every subset of the M SAs (2^M, M), and the posterior variances (B, 2^M, K) of each from
    the one-shot information form (I + Psi_pr J(Q))^-1 Psi_pr."""
    m, k = net.n_sensors, net.state_dim
    subsets = ((np.arange(1 << m)[:, None] >> np.arange(m)) & 1).astype(bool)
    info = np.einsum("sm,mkl->skl", subsets.astype(float), net.information)
    system = np.eye(k) + prior[:, None] @ info[None]
    post = np.linalg.solve(system, np.broadcast_to(prior[:, None], system.shape))
    return subsets, np.diagonal(post, axis1=2, axis2=3)


def brute_force(prior, net, xi2_bar, c):
    """The rule of the optimal scheduler's docstring, by enumeration: per episode, the least
    power, whether any set meets the requirement, and the least ratio r."""
    subsets, variance = subset_posteriors(prior, net)
    ratio = np.max(variance / xi2_bar[:, None], axis=2)
    ratio = np.where(subsets.sum(axis=1) <= c, ratio, np.inf)  # |Q| <= C
    least = ratio.min(axis=1)
    feasible = least <= 1.0
    bound = np.where(feasible, 1.0, least * (1.0 + TIE_RTOL))
    power = np.where(ratio <= bound[:, None], subsets @ net.power_w, np.inf).min(axis=1)
    return power, feasible, least


# --------------------------------------------------------------------------------------------
# Random cases
# --------------------------------------------------------------------------------------------
def random_case_network(rng: np.random.Generator, m: int, k: int, kind: str) -> SensorNetwork:
    """M SAs over K features. ``unit``: each reads one feature (a random gain, some of them
    reading the same feature twice, D = 2); ``mixed``: some SAs read two features;
    ``dense``: D = 2 readings of every feature with correlated noise."""
    power = rng.uniform(0.1, 1.0, m)
    distance = rng.uniform(1.0, 20.0, m)
    if kind == "dense":
        H = rng.standard_normal((m, 2, k))
        a = rng.standard_normal((m, 2, 2))
        noise = 0.01 * (a @ a.swapaxes(1, 2) + 0.05 * np.eye(2))
        return SensorNetwork(H, 0.5 * (noise + noise.swapaxes(1, 2)), distance, power)
    feature = rng.integers(0, k, m)
    H = np.zeros((m, 1, k))
    H[np.arange(m), 0, feature] = rng.choice([-1.0, 1.0], m) * rng.uniform(0.5, 2.0, m)
    if kind == "mixed":
        two = np.flatnonzero(rng.random(m) < 0.5)
        other = (feature[two] + rng.integers(1, k, len(two))) % k
        H[two, 0, other] = rng.normal(0.0, 1.0, len(two))
    variance = np.exp(rng.uniform(np.log(1e-4), np.log(1e-1), m))
    return SensorNetwork(H, variance[:, None, None], distance, power)


def random_priors(rng: np.random.Generator, b: int, k: int):
    """PSD priors of random rank (singular ones too) and scale, and requirements from 1000x
    below to 2x above their variances."""
    rank = rng.integers(1, k + 1, b)
    a = rng.standard_normal((b, k, k)) * (np.arange(k) < rank[:, None, None])
    a *= np.exp(rng.uniform(-3.0, 0.0, (b, k, 1)))
    prior = a @ a.swapaxes(1, 2)
    prior = 0.5 * (prior + prior.swapaxes(1, 2))
    variance = np.diagonal(prior, axis1=1, axis2=2)
    return prior, variance * 10.0 ** rng.uniform(-3.0, 0.3, (b, k)) + 1e-12


def cases(seed: int, groups: int = GROUPS):
    """(network, priors, requirements, C) groups: M in [1, 12], K in {2, 3}, C in [1, M]."""
    rng = np.random.default_rng(seed)
    for g in range(groups):
        kind = ("unit", "mixed", "dense")[g % 3]
        k = 3 if g % 5 == 0 else 2
        m = int(rng.integers(1, 13))
        net = random_case_network(rng, m, k, kind)
        prior, xi2_bar = random_priors(rng, EPISODES, k)
        yield kind, net, prior, xi2_bar, int(rng.integers(1, m + 1))


def _power(schedule, net) -> np.ndarray:
    return schedule.mask @ net.power_w


# --------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------
def test_optimal_equals_the_brute_force_and_never_costs_more_than_algorithm_1():
    seen = {"feasible": 0, "infeasible": 0, "unit": 0, "mixed": 0, "dense": 0, "beats": 0}
    for kind, net, prior, xi2_bar, c in cases(seed=0):
        got = optimal_schedule(prior, net, xi2_bar, c)
        power, feasible, _ = brute_force(prior, net, xi2_bar, c)
        np.testing.assert_allclose(_power(got, net), power, rtol=1e-9, atol=0, err_msg=kind)
        np.testing.assert_array_equal(meets_requirement(got.posterior, xi2_bar), feasible)
        assert np.all(got.mask.sum(axis=1) <= c)
        # Against Algorithm 1 on the same case.
        voi = voi_schedule(prior, net, xi2_bar, c)
        both = feasible & meets_requirement(voi.posterior, xi2_bar)
        assert np.all(_power(got, net)[both] <= _power(voi, net)[both] * (1 + 1e-12))
        seen["beats"] += int(np.sum(_power(got, net)[both] < 0.999 * _power(voi, net)[both]))
        seen["feasible"] += int(feasible.sum())
        seen["infeasible"] += int((~feasible).sum())
        seen[kind] += len(prior)
    # The cases span what the test claims: >= 2000, every kind, feasible and infeasible, and
    # Algorithm 1 is beaten often (else the comparison would be vacuous).
    assert sum(seen[kind] for kind in ("unit", "mixed", "dense")) >= 2000
    assert min(seen.values()) > 100, seen


def test_the_general_search_equals_the_unit_row_search(monkeypatch):
    """On unit-row networks, the branch and bound (forced) gives the fast search's powers."""
    rng = np.random.default_rng(1)
    for _ in range(40):
        m = int(rng.integers(1, 13))
        net = random_case_network(rng, m, 2, "unit")
        prior, xi2_bar = random_priors(rng, EPISODES, 2)
        c = int(rng.integers(1, m + 1))
        fast = optimal_schedule(prior, net, xi2_bar, c)
        with monkeypatch.context() as patch:
            patch.setattr(optimal, "_make_unit_plan", lambda network, c: None)
            tree_net = SensorNetwork(net.H, net.noise_cov, net.distance, net.power_w)
            tree = optimal_schedule(prior, tree_net, xi2_bar, c)
        assert optimal._make_unit_plan(net, c) is not None
        np.testing.assert_allclose(_power(tree, net), _power(fast, net), rtol=1e-9, atol=0)


def test_infeasible_ties_go_to_the_least_power():
    """A diagonal prior whose position cannot be met: velocity SAs leave the ratio as it is,
    so the least-ratio sets tie, and the least power among them takes no velocity SA."""
    H = np.zeros((4, 1, 2))
    H[[0, 1], 0, 0] = 1.0
    H[[2, 3], 0, 1] = 1.0
    net = SensorNetwork(H, np.full((4, 1, 1), 1e-2), np.ones(4), np.array([1.0, 2.0, 0.1, 0.2]))
    prior = np.diag([1.0, 1.0])[None]
    xi2_bar = np.array([[1e-6, 1.0]])  # velocity is met by the prior; position never is
    got = optimal_schedule(prior, net, xi2_bar, 4)
    np.testing.assert_array_equal(got.mask[0], [True, True, False, False])
    np.testing.assert_array_equal(got.order[0], [0, 1, -1, -1])  # by increasing power


def test_a_met_prior_schedules_nobody_and_order_is_by_power():
    cfg = load_config()
    net = random_network(cfg)
    prior = np.tile(np.diag([1e-3, 1e-5]), (6, 1, 1))
    scale = np.array([2.0, 1.0, 1.5, 0.01, 0.05, 0.5])  # the prior meets xi2_bar in the first 3
    xi2_bar = np.array([1e-3, 1e-5]) * scale[:, None]
    got = optimal_schedule(prior, net, xi2_bar, 25)  # C > M pads the order
    assert got.order.shape == (6, 25)
    half = np.all(np.diagonal(prior, axis1=1, axis2=2) <= xi2_bar, axis=1)
    assert half.any() and not half.all()
    assert not got.mask[half].any()
    for b in np.flatnonzero(~half):
        chosen = got.order[b][got.order[b] >= 0]
        np.testing.assert_array_equal(np.sort(chosen), np.flatnonzero(got.mask[b]))
        assert np.all(np.diff(net.power_w[chosen]) >= 0)
        np.testing.assert_array_equal(got.order[b, len(chosen) :], -1)


def test_a_network_without_powers_is_refused():
    net = random_network(load_config())
    bare = SensorNetwork(net.H, net.noise_cov, net.distance)
    prior = np.diag([1.0, 1.0])[None]
    with pytest.raises(ValueError, match=r"network\.power_w"):
        optimal_schedule(prior, bare, np.array([[1e-3, 1e-5]]), 10)


def test_a_search_too_large_says_what_to_do(monkeypatch):
    rng = np.random.default_rng(4)
    net = random_case_network(rng, 10, 2, "dense")
    prior, xi2_bar = random_priors(rng, EPISODES, 2)
    monkeypatch.setattr(optimal, "MAX_NODES", 3)
    with pytest.raises(ValueError, match=r"passed 3 branch-and-bound nodes .* fewer SAs"):
        optimal_schedule(prior, net, xi2_bar * 1e-3, 5)


def test_rounding_that_finds_no_set_keeps_the_least_ratio_set(monkeypatch):
    """Should rounding put every set just outside the target, the unit-row search keeps the
    least-ratio set: the top SAs of each feature by information."""
    rng = np.random.default_rng(6)
    net = random_case_network(rng, 8, 2, "unit")
    prior, xi2_bar = random_priors(rng, EPISODES, 2)
    xi2_bar *= 1e-6  # out of reach: the least-ratio set is the answer anyway
    expected = optimal_schedule(prior, net, xi2_bar, 3)
    monkeypatch.setattr(
        optimal, "_least_last_information", lambda psi, target, last: np.full(psi.shape[2:], np.inf)
    )
    got = optimal_schedule(prior, net, xi2_bar, 3)
    _, _, least = brute_force(prior, net, xi2_bar, 3)
    ratio = np.max(np.diagonal(got.posterior, axis1=1, axis2=2) / xi2_bar, axis=1)
    np.testing.assert_allclose(ratio, least, rtol=1e-9)
    np.testing.assert_allclose(_power(got, net), _power(expected, net), rtol=1e-9)
