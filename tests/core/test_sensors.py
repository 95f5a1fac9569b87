"""The SA network: the default layout, observe() statistics, and per-SA error variances."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from conftest import correlated_network
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.loading import load_config
from reverb_twin.core.radio.sensors import SensorNetwork, network_from_config, random_network
from reverb_twin.core.random_streams import EpisodeStreams


def test_default_network_layout(cfg, network):
    n_position, n_velocity = cfg.network.sensors_per_feature
    m = n_position + n_velocity
    assert network.n_sensors == m and network.state_dim == 2
    assert network.H.shape == (m, 1, 2) and network.noise_cov.shape == (m, 1, 1)
    position = np.all(network.H[:, 0] == [1.0, 0.0], axis=1)
    velocity = np.all(network.H[:, 0] == [0.0, 1.0], axis=1)
    assert position.sum() == n_position and velocity.sum() == n_velocity
    net = cfg.network
    assert np.all((network.distance >= net.min_distance) & (network.distance <= net.max_distance))
    std = np.sqrt(network.noise_cov[:, 0, 0])
    (x_low, x_high), (v_low, v_high) = net.noise_std_range
    assert np.all((std[position] >= x_low) & (std[position] <= x_high))
    assert np.all((std[velocity] >= v_low) & (std[velocity] <= v_high))
    # The layout is drawn once from network.layout_seed; another rng gives another layout.
    np.testing.assert_array_equal(random_network(cfg).distance, network.distance)
    other = random_network(cfg, np.random.default_rng(1))
    assert not np.array_equal(other.distance, network.distance)
    np.testing.assert_array_equal(network_from_config(cfg).noise_cov, network.noise_cov)


def test_layout_is_uniform_over_the_annulus_and_noise_uniform_in_range(low_noise_cfg):
    # 0.1's scenario: d in [1, 20] m, noise std U[0.01, 0.1] and U[0.001, 0.01], independent of
    # the distance (noise_distance_weight 0).
    cfg = low_noise_cfg.with_overrides({"network.sensors_per_feature": [2000, 2000]})
    net = random_network(cfg, np.random.default_rng(3))
    # Uniform over the disc, d >= d_min: d^2 ~ U[d_min^2, d_max^2].
    assert stats.kstest(net.distance**2, stats.uniform(1.0, 399.0).cdf).pvalue > 1e-3
    std = np.sqrt(net.noise_cov[:, 0, 0])
    pos = net.H[:, 0, 0] == 1
    assert stats.kstest(std[pos], stats.uniform(0.01, 0.09).cdf).pvalue > 1e-3
    assert stats.kstest(std[~pos], stats.uniform(0.001, 0.009).cdf).pvalue > 1e-3


@pytest.mark.parametrize("kind", ["default", "correlated"])
def test_observe_mean_and_covariance(network, kind):
    net = network if kind == "default" else correlated_network(np.random.default_rng(4), 5)
    n, m, d = 40_000, net.n_sensors, net.H.shape[1]
    state = np.tile([-0.3, 0.02], (n, 1))
    readings = net.observe(state, np.ones((n, m), dtype=bool), np.random.default_rng(5))
    assert readings.shape == (n, m, d) and not np.isnan(readings).any()
    noise = readings - np.einsum("mdk,k->md", net.H, state[0])
    var = np.diagonal(net.noise_cov, axis1=1, axis2=2)
    assert np.all(np.abs(noise.mean(axis=0)) < 5 * np.sqrt(var / n))
    for i in range(m):
        cov = net.noise_cov[i]
        sample = np.atleast_2d(np.cov(noise[:, i].T))
        se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / n)
        assert np.all(np.abs(sample - cov) < 5 * se), i


def test_observe_is_nan_where_unscheduled_and_draws_the_same_noise_under_any_mask(network):
    rng = np.random.default_rng(6)
    b, m = 300, network.n_sensors
    state = rng.uniform([-1.2, -0.07], [0.6, 0.07], (b, 2))
    mask_a, mask_b = rng.random((b, m)) < 0.5, rng.random((b, m)) < 0.3
    read_a = network.observe(state, mask_a, np.random.default_rng(7))
    read_b = network.observe(state, mask_b, np.random.default_rng(7))
    assert np.all(np.isnan(read_a[~mask_a])) and not np.isnan(read_a[mask_a]).any()
    both = mask_a & mask_b
    assert both.sum() > 500
    np.testing.assert_array_equal(read_a[both], read_b[both])
    nobody = network.observe(state, np.zeros((b, m), dtype=bool), np.random.default_rng(7))
    assert np.isnan(nobody).all()


def test_observe_with_per_episode_streams_matches_each_episode_alone(network):
    state = np.array([[-0.5, 0.0], [0.1, 0.03], [0.4, -0.01]])
    mask = np.ones((3, network.n_sensors), dtype=bool)
    batch = network.observe(
        state, mask, EpisodeStreams([np.random.default_rng(s) for s in (1, 2, 3)])
    )
    for i, s in enumerate((1, 2, 3)):
        alone = network.observe(
            state[i : i + 1], mask[:1], EpisodeStreams([np.random.default_rng(s)])
        )
        np.testing.assert_array_equal(batch[i], alone[0])


def test_feature_variance_and_measures_with_correlated_two_row_readings():
    r = np.array([[0.04, 0.012], [0.012, 0.01]])  # non-diagonal C_w, D = 2
    H = np.array(
        [
            [[1.0, 0.0], [0.0, 1.0]],  # reads x and v, with correlated errors
            [[1.0, 0.0], [1.0, 0.0]],  # reads x twice
            [[2.0, 0.0], [0.0, 0.0]],  # reads 2x, second row empty
        ]
    )
    net = SensorNetwork(H=H, noise_cov=np.stack([r, r, r]), distance=np.array([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(net.measures, [[True, True], [True, False], [True, False]])
    det = r[0, 0] * r[1, 1] - r[0, 1] ** 2
    expected = np.array(
        [
            # H = I: 1 / [C_w^-1]_kk, the error variance of one feature given the other.
            [det / r[1, 1], det / r[0, 0]],
            # Best linear unbiased estimate of x from two correlated readings of it.
            [det / (r[0, 0] + r[1, 1] - 2 * r[0, 1]), np.inf],
            # o_1 = 2 x + w_1, and w_2 tells about w_1 through their correlation.
            [det / r[1, 1] / 4.0, np.inf],
        ]
    )
    np.testing.assert_allclose(net.feature_variance, expected, rtol=1e-12)
    # The Kalman posterior of a vague prior agrees: one SA's reading of x from a flat x-prior,
    # with v known exactly for SA 0 (so that the other feature is "given").
    for m, (h, k) in enumerate([(H[0], 0), (H[1], 0), (H[2], 0)]):
        prior = np.diag([1e3, 1e-300 if m == 0 else 1e3])
        gain = prior @ h.T @ np.linalg.inv(h @ prior @ h.T + r)
        post = (np.eye(2) - gain @ h) @ prior
        np.testing.assert_allclose(post[k, k], expected[m, k], rtol=1e-4)


def test_scalar_feature_variance_is_noise_over_gain_squared(network):
    h = network.H[:, 0]
    k = np.argmax(h != 0, axis=1)
    every = np.arange(network.n_sensors)
    var = network.feature_variance[every, k]
    np.testing.assert_allclose(var, network.noise_cov[:, 0, 0] / h[every, k] ** 2)
    assert np.all(np.isinf(network.feature_variance[every, 1 - k]))


def test_explicit_sensors_from_config():
    spec = {"H": [[1.0, 0.5]], "noise_cov": [[0.01]], "distance": 7.0}
    cfg = load_config().with_overrides({"network.sensors": [spec, {**spec, "distance": 3.0}]})
    net = network_from_config(cfg)
    assert net.n_sensors == 2
    np.testing.assert_array_equal(net.distance, [7.0, 3.0])
    np.testing.assert_array_equal(net.measures, [[True, True], [True, True]])


def test_bad_network_arrays_are_rejected():
    H, cov, d = np.zeros((2, 1, 2)), np.full((2, 1, 1), 0.01), np.array([1.0, 2.0])
    with pytest.raises(ConfigError, match=r"H must have shape \(M, D, K\)"):
        SensorNetwork(H=H[0], noise_cov=cov, distance=d)
    with pytest.raises(ConfigError, match=r"noise_cov must have shape \(2, 1, 1\)"):
        SensorNetwork(H=H, noise_cov=cov[:1], distance=d)
    with pytest.raises(ConfigError, match=r"noise_cov\[1\] must be positive definite"):
        SensorNetwork(H=H, noise_cov=np.array([[[0.01]], [[0.0]]]), distance=d)
    with pytest.raises(ConfigError, match=r"distance must be 2 values in \(0, inf\)"):
        SensorNetwork(H=H, noise_cov=cov, distance=np.array([1.0, -2.0]))


def test_noise_scale_multiplies_every_drawn_std_and_changes_nothing_else(cfg, network):
    # The reference: the layout drawn by hand, as random_network draws it without a scale
    # (the default's noise grows with distance, w = network.noise_distance_weight).
    _, low, high, drawn, distance = _drawn_by_hand(cfg)
    net, w = cfg.network, cfg.network.noise_distance_weight
    u = (drawn - low) / (high - low)
    r = (distance - net.min_distance) / (net.max_distance - net.min_distance)
    std = low + (high - low) * ((1 - w) * u + w * r)
    unit = random_network(cfg.with_overrides({"network.noise_scale": 1.0}))
    np.testing.assert_allclose(np.sqrt(unit.noise_cov[:, 0, 0]), std, rtol=1e-12)
    for name in ("H", "noise_cov", "distance"):
        np.testing.assert_array_equal(getattr(unit, name), getattr(network, name))
    doubled = random_network(cfg.with_overrides({"network.noise_scale": 2.0}))
    unit_std = np.sqrt(unit.noise_cov[:, 0, 0])
    np.testing.assert_allclose(np.sqrt(doubled.noise_cov[:, 0, 0]), 2 * unit_std, rtol=1e-15)
    np.testing.assert_array_equal(doubled.distance, network.distance)
    np.testing.assert_array_equal(doubled.H, network.H)


def test_noise_scale_multiplies_listed_covariances_by_its_square():
    specs = [
        {
            "H": [[1.0, 0.0], [0.0, 1.0]],
            "noise_cov": [[0.01, 0.002], [0.002, 0.001]],
            "distance": 5,
        },
        {"H": [[1.0, 1.0], [1.0, -1.0]], "noise_cov": [[0.02, 0.0], [0.0, 0.02]], "distance": 9},
    ]
    cfg = load_config().with_overrides({"network.sensors": specs})
    listed = np.array([s["noise_cov"] for s in specs])
    np.testing.assert_array_equal(network_from_config(cfg).noise_cov, listed)
    doubled = network_from_config(cfg.with_overrides({"network.noise_scale": 2.0}))
    np.testing.assert_array_equal(doubled.noise_cov, 4 * listed)
    # Twice the std, whatever the correlation: every reading's error variance is 4x.
    np.testing.assert_allclose(
        doubled.feature_variance, 4 * network_from_config(cfg).feature_variance, rtol=1e-14
    )


def _drawn_by_hand(cfg):
    """u, then the distances, drawn as random_network draws them (network.layout_seed)."""
    rng = np.random.default_rng(cfg.network.layout_seed)
    features = np.repeat([0, 1], cfg.network.sensors_per_feature)
    low, high = np.array(cfg.network.noise_std_range).T
    u = rng.uniform(low[features], high[features])  # the draw of the network before w existed
    net = cfg.network
    distance = np.sqrt(rng.uniform(net.min_distance**2, net.max_distance**2, len(features)))
    return features, low[features], high[features], u, distance


@pytest.mark.parametrize("seed", [2024, 0, 7])
def test_noise_distance_weight_zero_gives_the_network_of_before_bit_for_bit(
    cfg, low_noise_cfg, seed
):
    # The default's counts and ranges at w = 0, and 0.1's scenario, whose file sets w = 0.
    overrides = {"network.layout_seed": seed, "network.noise_scale": 1.5}
    for config in (
        cfg.with_overrides(overrides | {"network.noise_distance_weight": 0.0}),
        low_noise_cfg.with_overrides(overrides),
    ):
        _, _, _, std, distance = _drawn_by_hand(config)
        net = random_network(config)
        np.testing.assert_array_equal(net.noise_cov[:, 0, 0], (std * 1.5) ** 2)
        np.testing.assert_array_equal(net.distance, distance)


def test_noise_distance_weight_mixes_the_uniform_draw_and_the_normalized_distance(cfg):
    features, low, high, drawn, distance = _drawn_by_hand(cfg)
    u = (drawn - low) / (high - low)
    r = (distance - 1.0) / (20.0 - 1.0)
    for w in (0.3, 1.0):
        net = random_network(cfg.with_overrides({"network.noise_distance_weight": w}))
        np.testing.assert_array_equal(net.distance, distance)  # the layout does not move
        expected = low + (high - low) * ((1 - w) * u + w * r)
        np.testing.assert_allclose(np.sqrt(net.noise_cov[:, 0, 0]), expected, rtol=1e-12)
    # w = 1: per feature, the std grows strictly with the distance, within [low, high].
    std = np.sqrt(net.noise_cov[:, 0, 0])
    for k in (0, 1):
        mine = features == k
        by_distance = std[mine][np.argsort(distance[mine])]
        assert np.all(np.diff(by_distance) > 0)
        assert np.all((by_distance >= low[mine][0]) & (by_distance <= high[mine][0]))


@pytest.mark.parametrize("weight", [-0.1, 1.5])
def test_noise_distance_weight_out_of_range_is_refused_naming_the_field(cfg, weight):
    with pytest.raises(ConfigError, match=r"^network\.noise_distance_weight = .* allowed \[0, 1\]"):
        cfg.with_overrides({"network.noise_distance_weight": weight})


@pytest.mark.parametrize("weight", [0.0, 0.5, 1.0])
def test_listed_sensors_are_taken_as_listed_whatever_the_noise_distance_weight(cfg, weight):
    # w shapes a drawn network only, as noise_std_range does; a listed SA keeps its C_w.
    specs = [
        {"H": [[1.0, 0.0]], "noise_cov": [[0.01]], "distance": 5.0},
        {"H": [[0.0, 1.0]], "noise_cov": [[4e-6]], "distance": 18.0},
    ]
    config = cfg.with_overrides({"network.sensors": specs, "network.noise_distance_weight": weight})
    assert config.network.noise_distance_weight == weight
    net = network_from_config(config)
    np.testing.assert_array_equal(net.H, [s["H"] for s in specs])
    np.testing.assert_array_equal(net.noise_cov, [s["noise_cov"] for s in specs])
    np.testing.assert_array_equal(net.distance, [5.0, 18.0])
