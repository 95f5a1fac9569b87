"""The sensing agents (SAs): o_{t,m} = H_m s_t + w_{t,m}, w_{t,m} ~ N(0, C_w_m) (paper Sec. II-A).

A :class:`SensorNetwork` holds M SAs, each with its observation matrix H_m (D x K), its noise
covariance C_w_m (D x D, not necessarily diagonal), its distance d_m to the access point and,
once a channel is known, its Lemma 1 transmit power p_m (what the energy-aware schedulers weigh).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from reverb_twin.core.config.checks import ConfigError, check_batch, check_covariance
from reverb_twin.core.config.schema import Config
from reverb_twin.core.radio.channel import required_power
from reverb_twin.core.random_streams import RandomSource, psd_factor, standard_normal
from reverb_twin.core.row_products import row_matmul


@dataclass(frozen=True)
class SensorNetwork:
    """M sensing agents. H (M, D, K), noise_cov (M, D, D), distance (M,), all float64; power_w
    (M,), each SA's Lemma 1 transmit power [W] under a channel, or None where none is known (the
    networks of a config have it; the twin sets it from its own channel)."""

    H: np.ndarray
    noise_cov: np.ndarray
    distance: np.ndarray
    power_w: np.ndarray | None = None

    def __post_init__(self) -> None:
        H = np.asarray(self.H, dtype=np.float64)
        cov = np.asarray(self.noise_cov, dtype=np.float64)
        dist = np.asarray(self.distance, dtype=np.float64)
        if H.ndim != 3 or H.shape[0] < 1:
            raise ConfigError(
                f"SensorNetwork.H must have shape (M, D, K) with M >= 1, got {H.shape}"
            )
        m, d, _ = H.shape
        if cov.shape != (m, d, d):
            raise ConfigError(
                f"SensorNetwork.noise_cov must have shape {(m, d, d)}, got {cov.shape}"
            )
        for i in range(m):
            check_covariance(f"SensorNetwork.noise_cov[{i}]", cov[i].tolist(), d)
            if np.linalg.eigvalsh(cov[i]).min() <= 0:
                raise ConfigError(f"SensorNetwork.noise_cov[{i}] must be positive definite")
        if dist.shape != (m,) or not np.all(dist > 0):
            raise ConfigError(f"SensorNetwork.distance must be {m} values in (0, inf), got {dist}")
        arrays = {"H": H, "noise_cov": cov, "distance": dist}
        if self.power_w is not None:
            power = np.asarray(self.power_w, dtype=np.float64)
            if power.shape != (m,):
                raise ConfigError(f"SensorNetwork.power_w must hold {m} values, got {power.shape}")
            bad = np.flatnonzero(~(np.isfinite(power) & (power > 0)))
            if bad.size:
                raise ConfigError(
                    f"SensorNetwork.power_w[{bad[0]}] = {power[bad[0]]} is out of range: allowed "
                    "finite (0, inf) W (check the channel's values)"
                )
            arrays["power_w"] = power
        for name, value in arrays.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def with_power(self, power_w: np.ndarray) -> SensorNetwork:
        """The same SAs, transmitting at ``power_w`` (M,) [W]."""
        return SensorNetwork(self.H, self.noise_cov, self.distance, power_w)

    def subset(self, index: np.ndarray) -> SensorNetwork:
        """The network of SAs ``index`` only (their readings, noise, distances and powers)."""
        power = None if self.power_w is None else self.power_w[index]
        return SensorNetwork(self.H[index], self.noise_cov[index], self.distance[index], power)

    @property
    def n_sensors(self) -> int:
        """M."""
        return self.H.shape[0]

    @property
    def state_dim(self) -> int:
        """K."""
        return self.H.shape[2]

    @cached_property
    def information(self) -> np.ndarray:
        """H_m^T C_w_m^{-1} H_m (M, K, K): what a reading of SA m adds to the inverse covariance."""
        return self.H.swapaxes(1, 2) @ np.linalg.solve(self.noise_cov, self.H)

    @cached_property
    def weight(self) -> np.ndarray:
        """H_m^T C_w_m^{-1} (M, K, D): maps SA m's innovation into information space."""
        return np.linalg.solve(self.noise_cov, self.H).swapaxes(1, 2)

    @cached_property
    def measures(self) -> np.ndarray:
        """Boolean (M, K): SA m measures feature k (SA_m -> s_k in eq. finding_state)."""
        return np.any(self.H != 0, axis=1)

    @cached_property
    def feature_variance(self) -> np.ndarray:
        """(M, K): SA m's error variance for feature k, 1 / [H_m^T C_w_m^{-1} H_m]_kk.

        For a scalar reading o = h_k s_k + w this is var(w) / h_k^2; inf where m does not measure k.
        """
        diag = np.diagonal(self.information, axis1=1, axis2=2)
        with np.errstate(divide="ignore"):
            return np.where(self.measures & (diag > 0), 1.0 / diag, np.inf)

    @cached_property
    def _noise_factor(self) -> np.ndarray:
        return psd_factor(self.noise_cov)

    def observe(self, true_state: np.ndarray, mask: np.ndarray, rng: RandomSource) -> np.ndarray:
        """Readings o_m = H_m s + w_m (B, M, D); NaN where the SA was not scheduled.

        Noise is drawn for every SA whatever the mask, so the random stream, and therefore every
        other draw, is the same under any scheduler (common random numbers across schemes).
        A ValueError names a state that is not a finite, non-empty (B, K) or a mask not (B, M).
        """
        m, d, k = self.H.shape
        true_state = check_batch("true_state", true_state, (k,), f"(B, K) = (B, {k})")
        b = len(true_state)
        if np.shape(mask) != (b, m):
            raise ValueError(f"mask must have shape (B, M) = {(b, m)}, got {np.shape(mask)}")
        clean = row_matmul(true_state, self.H.reshape(m * d, k).T).reshape(b, m, d)
        white = standard_normal(rng, b, (m, d))
        if d == 1:  # scalar readings: the factor of C_w_m is the noise std
            noise = white * self._noise_factor[:, :, 0]
        else:
            noise = np.einsum("mde,bme->bmd", self._noise_factor, white)
        return np.where(np.asarray(mask, dtype=bool)[:, :, None], clean + noise, np.nan)


def random_network(config: Config, rng: np.random.Generator | None = None) -> SensorNetwork:
    """The default network (docs/design.md, 'Parameters'): for each feature k, n_k scalar SAs with
    H = e_k^T, placed uniformly over the disc of radius d_max around the AP and at least d_min
    away. SA m, of feature k, at distance d_m, has the noise std

        std_m = noise_scale * (low_k + (high_k - low_k) * ((1 - w) * u_m + w * r_m)),
        u_m ~ U[0, 1],   r_m = (d_m - d_min) / (d_max - d_min)  (0 where d_max = d_min),

    with [low_k, high_k] = network.noise_std_range[k] and w = network.noise_distance_weight:
    w = 0 draws the std uniformly over the range (the paper's set-up), w = 1 makes it grow
    linearly with the distance from low_k at d_min to high_k at d_max. ``rng`` defaults to one
    seeded by network.layout_seed; it draws u (M), then the distances (M), whatever w is, and
    the scale comes after the draws, so neither w nor the scale changes any other number.
    """
    net = config.network
    rng = rng if rng is not None else np.random.default_rng(net.layout_seed)
    k = config.plant.state_dim
    features = np.repeat(np.arange(k), net.sensors_per_feature)
    m = len(features)
    H = np.zeros((m, 1, k))
    H[np.arange(m), 0, features] = 1.0
    low, high = np.array(net.noise_std_range).T
    u = rng.uniform(0.0, 1.0, m)
    # Uniform over the annulus d_min <= d <= d_max: the squared radius is uniform.
    distance = np.sqrt(rng.uniform(net.min_distance**2, net.max_distance**2, m))
    span = net.max_distance - net.min_distance
    r = (distance - net.min_distance) / span if span > 0 else np.zeros(m)
    w = net.noise_distance_weight
    share = (1.0 - w) * u + w * r
    std = (low[features] + (high[features] - low[features]) * share) * net.noise_scale
    return SensorNetwork(
        H=H,
        noise_cov=(std**2)[:, None, None],
        distance=distance,
        power_w=required_power(distance, config.channel),
    )


def network_from_config(config: Config, rng: np.random.Generator | None = None) -> SensorNetwork:
    """The explicit SAs of ``network.sensors`` when given (each C_w_m times
    network.noise_scale^2), else :func:`random_network`; with the Lemma 1 powers of
    ``config.channel``."""
    specs = config.network.sensors
    if not specs:
        return random_network(config, rng)
    distance = np.array([s.distance for s in specs])
    return SensorNetwork(
        H=np.array([s.H for s in specs]),
        noise_cov=np.array([s.noise_cov for s in specs]) * config.network.noise_scale**2,
        distance=distance,
        power_w=required_power(distance, config.channel),
    )
