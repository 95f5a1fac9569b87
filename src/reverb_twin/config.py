"""Typed, validated configuration of a REVERB experiment.

Every parameter of DESIGN.md's table lives here, in one frozen dataclass per concept. The paper's
set-up is the packaged file ``configs/paper.toml``, where each value carries a comment with its
source. Bad values raise :class:`ConfigError` naming the field and the allowed range or the
expected type, before any work starts; an unknown field is an error too, so a typo cannot pass
silently. A config whose Lemma 1 power is not finite and positive is refused (:func:`check_power`).

>>> cfg = load_config()                                   # the paper's set-up
>>> cfg = cfg.with_overrides({"twin.max_sensors": 5})     # change one field from Python
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import reprlib
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

Matrix = tuple[tuple[float, ...], ...]


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of its allowed range."""


# --------------------------------------------------------------------------------------------
# Allowed ranges. Each says why its ends are where they are. The model's limits were found by
# test: tests/test_config.py computes Lemma 1's power at the ends of the channel's ranges and
# refuses just beyond them, and shows where the inverse Marcum Q and the EKF stop being finite.
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Range:
    """The allowed values of a numeric field, and the reason for its ends."""

    low: float
    high: float
    low_open: bool = False
    high_open: bool = False
    reason: str = ""

    def __contains__(self, value: float) -> bool:
        above = self.low < value if self.low_open else self.low <= value
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def __str__(self) -> str:
        ends = ", ".join(str(x) if isinstance(x, int) else f"{x:g}" for x in (self.low, self.high))
        text = "([("[not self.low_open] + ends + ")]"[not self.high_open]
        return f"{text} ({self.reason})" if self.reason else text


REAL = Range(-math.inf, math.inf, True, True)
POSITIVE = Range(0, math.inf, True, True)
NON_NEGATIVE = Range(0, math.inf, high_open=True)
COUNT = Range(1, math.inf, high_open=True)

VARIANCE = Range(
    1e-100,
    1e100,
    reason="a variance: the EKF's predict overflows above about 4e307, and a reading whose noise "
    "variance is below about 1e-308 has infinite information; these ends leave a wide margin",
)
VARIANCE_OR_ZERO = dataclasses.replace(VARIANCE, low=0)
COVARIANCE_ENTRY = dataclasses.replace(VARIANCE, low=-VARIANCE.high)
NOISE_STD = Range(
    1e-50,
    1e49,
    reason="a standard deviation, whose square is a variance within [1e-100, 1e100] (1e50 "
    "squares to just above 1e100)",
)
OBSERVATION_GAIN = Range(-1e50, 1e50, reason="so that H^T C_w^-1 H stays finite")
ETA = Range(1e-100, 1e100, reason="eta is a precision 1/xi^2, the inverse of a variance")
KAPPA = Range(0, 1e100, reason="so that kappa * eta stays finite")
SENSOR_COUNT = Range(1, 10_000, reason="every QI draws B x M readings")

DISTANCE = Range(1e-3, 1e6, reason="metres: 1 mm to 1000 km from the access point")
BANDWIDTH = Range(1.0, 1e12, reason="Hz: 1 Hz to 1 THz")
NOISE_POWER_DBM = Range(
    -200.0, 100.0, reason="-198.6 dBm is the thermal noise in 1 Hz at 1 K; 100 dBm is 10 MW"
)
RICIAN_FACTOR_DB = Range(
    -100.0,
    80.0,
    reason="the exact inverse Marcum Q of Lemma 1 is accurate up to 94 dB for every allowed "
    "outage probability and gives NaN from about 100 dB; Azari's formula stays finite up to "
    "about 3079 dB; -100 dB is Rayleigh fading",
)
OUTAGE_PROBABILITY = Range(
    1e-30,
    1,
    high_open=True,
    reason="the exact inverse Marcum Q of Lemma 1 fails from about 1e-44 down",
)
SYSTEM_GAIN = Range(1e-10, 1e10, reason="antenna and processing gains of -100 to 100 dB")
PATH_LOSS_EXPONENT = Range(1.0, 8.0, reason="free space is 2, dense urban and indoor about 6")
MAX_POWER = Range(
    0,
    math.inf,
    low_open=True,
    reason="watts; inf (or leaving it out) is no limit, as in the paper",
)
DEFAULT_ENERGY_WEIGHT = 0.2
"""The `energy` scheme's alpha unless the config says otherwise (examples/energy_aware_voi.py's
value, at which it spent 0.31 W per episode against REVERB's 2.39 W at the same position RMSE)."""
ENERGY_WEIGHT = Range(
    0,
    1,
    reason="the paper's alpha in eq. scheduling_problema: 0 weighs accuracy alone, 1 power alone "
    "(not the path-loss exponent, also called alpha)",
)
SPECTRAL_EFFICIENCY = Range(
    0,
    40,
    low_open=True,
    reason="bit/s/Hz; 40 needs an SNR of 120 dB, and the SNR threshold 2^x - 1 overflows "
    "beyond 1023",
)

N_ENVS = Range(1, 1024, reason="each env is a twin episode of M SAs")
ROLLOUT = Range(
    2,
    2**20,
    reason="Stable-Baselines3 asserts n_steps * n_envs > 1 (advantage normalization); the "
    "rollout buffer holds n_steps * n_envs transitions",
)
SDE_SAMPLE_FREQ = Range(
    -1, math.inf, high_open=True, reason="-1 or 0: a new gSDE noise only per rollout"
)
NOISE_DISTANCE_WEIGHT = Range(
    0,
    1,
    reason="the share of a drawn SA's noise std set by its distance: 0 draws it at random "
    "alone, 1 sets it by the distance alone",
)
NET_WIDTH = Range(1, 1024, reason="units per hidden layer")
NET_DEPTH = 8
UNIT = Range(0, 1, low_open=True)


# --------------------------------------------------------------------------------------------
# Small validators: each names the field and the expected type or the allowed range.
# --------------------------------------------------------------------------------------------
_SHORT = reprlib.Repr()
_SHORT.maxstring = _SHORT.maxother = 60
_SHORT.maxlong = 40


def _show(value: Any) -> str:
    """A value as an error message shows it: its repr, shortened."""
    return _SHORT.repr(value)


def _out_of_range(name: str, value: Any, allowed: Range | str) -> ConfigError:
    return ConfigError(f"{name} = {_show(value)} is out of range: allowed {allowed}")


def _number(name: str, value: Any, allowed: Range = REAL) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {_show(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond float64
        number = math.inf
    if not math.isfinite(number):
        raise ConfigError(f"{name} must be finite, got {_show(value)}")
    if number not in allowed:
        raise _out_of_range(name, value, allowed)
    return number


def _integer(name: str, value: Any, allowed: Range) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {_show(value)}")
    if value not in allowed:
        raise _out_of_range(name, value, allowed)
    return value


def _boolean(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{name} must be a boolean (true or false), got {_show(value)}")
    return value


def _choice(name: str, value: Any, choices: Sequence[str]) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{name} must be a string, got {_show(value)}")
    if value not in choices:
        raise ConfigError(f"{name} = {value!r} is unknown: allowed {', '.join(map(repr, choices))}")
    return value


def _table(name: str, value: Any, example: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{name} must be a table such as {example}, got {_show(value)}")
    return value


def _list(name: str, value: Any, of: str) -> Sequence:
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise ConfigError(f"{name} must be a list of {of}, got {_show(value)}")
    return value


def _integers(name: str, value: Any, allowed: Range) -> tuple[int, ...]:
    items = _list(name, value, "integers")
    return tuple(_integer(f"{name}[{i}]", v, allowed) for i, v in enumerate(items))


def _vector(
    name: str, value: Any, length: int | None = None, allowed: Range = REAL
) -> tuple[float, ...]:
    items = _list(name, value, "numbers")
    out = tuple(_number(f"{name}[{i}]", v, allowed) for i, v in enumerate(items))
    if length is not None and len(out) != length:
        raise ConfigError(
            f"{name} must have {length} entries (one per state feature), got {len(out)}"
        )
    return out


def _matrix(name: str, value: Any, allowed: Range = REAL) -> Matrix:
    if not _list(name, value, "rows"):
        raise ConfigError(f"{name} must be a non-empty list of rows, got {_show(value)}")
    rows = tuple(_vector(f"{name}[{i}]", row, allowed=allowed) for i, row in enumerate(value))
    if len({len(r) for r in rows}) != 1:
        raise ConfigError(f"{name} must be rectangular, got row lengths {[len(r) for r in rows]}")
    return rows


def check_covariance(name: str, matrix: Any, size: int | None = None) -> np.ndarray:
    """Validate a covariance: square, symmetric and positive semi-definite, with entries in
    :data:`COVARIANCE_ENTRY`."""
    rows = _matrix(name, matrix, allowed=COVARIANCE_ENTRY)
    cov = np.array(rows, dtype=np.float64)
    n = cov.shape[0]
    if cov.shape != (n, n) or (size is not None and n != size):
        want = f"({size}, {size})" if size is not None else "square"
        raise ConfigError(f"{name} has shape {cov.shape}, expected {want}")
    scale = max(float(np.max(np.abs(cov))), np.finfo(float).tiny)
    if not np.allclose(cov, cov.T, rtol=0.0, atol=1e-12 * scale):
        raise ConfigError(f"{name} must be symmetric, got {_show(rows)}")
    smallest = float(np.linalg.eigvalsh(cov).min())
    if smallest < -1e-12 * scale:
        raise ConfigError(
            f"{name} must be positive semi-definite: its smallest eigenvalue is {smallest:.3g} "
            "(allowed >= 0)"
        )
    return cov


# --------------------------------------------------------------------------------------------
# The sections
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlantConfig:
    """The physical process (DESIGN.md table: 'plant', 'process noise C_u'). No defaults here:
    a plant's numbers live in its default config (``load_config``)."""

    name: str
    process_noise_cov: Matrix
    max_episode_steps: int
    # Multiplies C_u's std (its covariance by the square): one scalar knob for a sweep or a
    # calibration, with C_u's shape and correlation kept. 1.0 leaves C_u as given.
    process_noise_scale: float = 1.0

    def __post_init__(self) -> None:
        from reverb_twin.plants import PLANTS  # local: plants import nothing from config

        _choice("plant.name", self.name, sorted(PLANTS))
        cov = check_covariance("plant.process_noise_cov", self.process_noise_cov, self.state_dim)
        object.__setattr__(self, "process_noise_cov", _tuples(cov.tolist()))
        _integer("plant.max_episode_steps", self.max_episode_steps, COUNT)
        largest = float(np.max(np.abs(cov)))
        high = math.sqrt(COVARIANCE_ENTRY.high / largest) if largest > 0 else math.inf
        reason = "process_noise_scale^2 * plant.process_noise_cov needs entries within "
        reason += f"+-{COVARIANCE_ENTRY.high:g}"
        scale_range = Range(0, high, low_open=True, high_open=math.isinf(high), reason=reason)
        _number("plant.process_noise_scale", self.process_noise_scale, scale_range)

    @property
    def scaled_process_noise_cov(self) -> np.ndarray:
        """C_u as the plant and the twin use it (K, K): process_noise_scale^2 *
        process_noise_cov. The one place the scale is applied."""
        return self.process_noise_scale**2 * np.array(self.process_noise_cov)

    @property
    def state_dim(self) -> int:
        from reverb_twin.plants import PLANTS, base

        return base.state_dim(PLANTS[self.name])


@dataclass(frozen=True)
class SensorSpec:
    """One explicitly given sensing agent: o_m = H_m s + w_m, w_m ~ N(0, C_w_m), at distance d_m."""

    H: Matrix
    noise_cov: Matrix
    distance: float


@dataclass(frozen=True)
class NetworkConfig:
    """The SA network. Either drawn at random (the default) or listed in ``sensors``.

    ``noise_scale`` multiplies every SA's noise std, whichever the layout: a drawn SA's std
    ~ U[low_k, high_k] becomes noise_scale * std, a listed SA's C_w_m becomes
    noise_scale^2 * C_w_m. It sweeps the sensor quality with everything else fixed (the same
    layout and draws); 1.0 leaves the network unchanged.

    ``noise_distance_weight`` w in [0, 1] lets a drawn SA's noise grow with its distance to the
    AP (``sensors.random_network`` states the equation); 0 draws it independently of distance.
    Like ``noise_std_range`` it shapes a drawn network only: listed ``sensors`` are taken as
    listed, whatever w.
    """

    sensors_per_feature: tuple[int, ...]
    noise_std_range: Matrix
    max_distance: float = 20.0
    min_distance: float = 1.0
    layout_seed: int = 2024
    sensors: tuple[SensorSpec, ...] = ()
    noise_scale: float = 1.0
    noise_distance_weight: float = 0.0

    def __post_init__(self) -> None:
        counts = _integers("network.sensors_per_feature", self.sensors_per_feature, NON_NEGATIVE)
        object.__setattr__(self, "sensors_per_feature", counts)
        ranges = _matrix("network.noise_std_range", self.noise_std_range, allowed=NOISE_STD)
        if (len(ranges), len(ranges[0])) != (len(counts), 2):
            raise ConfigError(
                f"network.noise_std_range has shape {(len(ranges), len(ranges[0]))}, expected "
                f"{(len(counts), 2)}: one [low, high] row per entry of network.sensors_per_feature "
                f"= {_show(list(counts))} (one entry per state feature)"
            )
        for i, (lo, hi) in enumerate(ranges):
            if lo > hi:
                raise ConfigError(
                    f"network.noise_std_range[{i}] = {[lo, hi]} is out of range: allowed "
                    "low <= high"
                )
        object.__setattr__(self, "noise_std_range", ranges)
        d_max = _number("network.max_distance", self.max_distance, DISTANCE)
        if _number("network.min_distance", self.min_distance, DISTANCE) > d_max:
            raise _out_of_range(
                "network.min_distance",
                self.min_distance,
                f"[{DISTANCE.low}, network.max_distance = {d_max}]",
            )
        _integer("network.layout_seed", self.layout_seed, NON_NEGATIVE)
        specs = tuple(
            self._spec(i, s) for i, s in enumerate(_list("network.sensors", self.sensors, "tables"))
        )
        object.__setattr__(self, "sensors", specs)
        if self.n_sensors not in SENSOR_COUNT:
            source = "network.sensors" if specs else "network.sensors_per_feature"
            raise ConfigError(
                f"{source} gives M = {self.n_sensors} sensing agents: allowed M in {SENSOR_COUNT}"
            )
        _number("network.noise_scale", self.noise_scale, self._noise_scale_range())
        _number("network.noise_distance_weight", self.noise_distance_weight, NOISE_DISTANCE_WEIGHT)

    def _noise_scale_range(self) -> Range:
        """The noise scales the model takes for this network: scaled, a drawn SA's std must
        stay within :data:`NOISE_STD`, and a listed SA's covariance must keep eigenvalues of
        at least, and entries of at most, the ends of :data:`VARIANCE` (as unscaled). 1.0 is
        always allowed, since the unscaled noise is already checked."""
        if self.sensors:
            smallest = min(np.linalg.eigvalsh(s.noise_cov).min() for s in self.sensors)
            largest = max(np.diagonal(s.noise_cov).max() for s in self.sensors)  # largest entry
            low, high = np.sqrt([VARIANCE.low / smallest, VARIANCE.high / largest])
            reason = "noise_scale^2 * network.sensors[*].noise_cov needs eigenvalues >= "
            reason += f"{VARIANCE.low:g} and entries <= {VARIANCE.high:g}"
        else:
            stds = np.array(self.noise_std_range)
            low, high = NOISE_STD.low / stds.min(), NOISE_STD.high / stds.max()
            reason = f"noise_scale * network.noise_std_range must lie in {NOISE_STD.low:g} to "
            reason += f"{NOISE_STD.high:g}"
        return Range(float(low), float(high), reason=reason)

    @staticmethod
    def _spec(index: int, spec: Any) -> SensorSpec:
        name = f"network.sensors[{index}]"
        if isinstance(spec, SensorSpec):
            spec = dataclasses.asdict(spec)
        _table(name, spec, "{H = [[1, 0]], noise_cov = [[0.01]], distance = 5}")
        _reject_unknown(name, spec, {"H", "noise_cov", "distance"})
        missing = {"H", "noise_cov", "distance"} - set(spec)
        if missing:
            raise ConfigError(f"{name} is missing {sorted(missing)}")
        H = _matrix(f"{name}.H", spec["H"], allowed=OBSERVATION_GAIN)
        cov = check_covariance(f"{name}.noise_cov", spec["noise_cov"], len(H))
        if np.linalg.eigvalsh(cov).min() < VARIANCE.low:
            raise ConfigError(
                f"{name}.noise_cov must be positive definite with eigenvalues in {VARIANCE}"
            )
        return SensorSpec(
            H=H,
            noise_cov=_tuples(cov.tolist()),
            distance=_number(f"{name}.distance", spec["distance"], DISTANCE),
        )

    @property
    def n_sensors(self) -> int:
        """M, the number of SAs."""
        return len(self.sensors) if self.sensors else sum(self.sensors_per_feature)


@dataclass(frozen=True)
class ChannelConfig:
    """Uplink channel and Lemma 1 (paper Table I; path loss is ours, DESIGN.md)."""

    bandwidth_hz: float = 5e6
    noise_power_dbm: float = -11.5
    rician_factor_db: float = 15.0
    outage_probability: float = 1e-5
    max_latency_s: float = 5e-3
    packet_bits: float = 1024.0
    system_gain: float = 1.0
    path_loss_exponent: float = 2.5
    power_method: str = "exact"
    # The most power an SA can transmit [W]. An SA whose Lemma 1 power exceeds it cannot meet
    # the latency target and is never scheduled. None (inf in a file): no limit, as in the paper.
    max_power_w: float | None = None

    def __post_init__(self) -> None:
        w = _number("channel.bandwidth_hz", self.bandwidth_hz, BANDWIDTH)
        _number("channel.noise_power_dbm", self.noise_power_dbm, NOISE_POWER_DBM)
        _number("channel.rician_factor_db", self.rician_factor_db, RICIAN_FACTOR_DB)
        _number("channel.outage_probability", self.outage_probability, OUTAGE_PROBABILITY)
        tau = _number("channel.max_latency_s", self.max_latency_s, POSITIVE)
        bits = _number("channel.packet_bits", self.packet_bits, POSITIVE)
        _number("channel.system_gain", self.system_gain, SYSTEM_GAIN)
        _number("channel.path_loss_exponent", self.path_loss_exponent, PATH_LOSS_EXPONENT)
        _choice("channel.power_method", self.power_method, ("exact", "azari"))
        if self.max_power_w == math.inf:  # one spelling of "no limit", so configs compare equal
            object.__setattr__(self, "max_power_w", None)
        if self.max_power_w is not None:
            _number("channel.max_power_w", self.max_power_w, MAX_POWER)
        if bits / (tau * w) not in SPECTRAL_EFFICIENCY:
            raise _out_of_range(
                "the spectral efficiency channel.packet_bits / (channel.max_latency_s * "
                "channel.bandwidth_hz)",
                bits / (tau * w),
                SPECTRAL_EFFICIENCY,
            )

    @property
    def rician_factor(self) -> float:
        """G on the linear scale."""
        return 10 ** (self.rician_factor_db / 10)

    @property
    def noise_power_w(self) -> float:
        """W * N0, the noise power over the bandwidth, in watts."""
        return 10 ** (self.noise_power_dbm / 10) * 1e-3


@dataclass(frozen=True, kw_only=True)
class TwinConfig:
    """The DT: requirement xi^2, capacity C and the initial belief (the plant's numbers come
    from its default config)."""

    dt_requirement: tuple[float, ...]
    max_sensors: int = 10
    initial_mean: tuple[float, ...]
    initial_variance: tuple[float, ...]
    # alpha of eq. scheduling_problema, for the `energy` scheme only (reverb_twin.energy).
    energy_weight: float = DEFAULT_ENERGY_WEIGHT

    def __post_init__(self) -> None:
        _vector("twin.dt_requirement", self.dt_requirement, allowed=VARIANCE)
        _integer("twin.max_sensors (C)", self.max_sensors, COUNT)
        _number("twin.energy_weight", self.energy_weight, ENERGY_WEIGHT)
        _vector("twin.initial_mean", self.initial_mean)
        _vector("twin.initial_variance", self.initial_variance, allowed=VARIANCE_OR_ZERO)


@dataclass(frozen=True)
class AgentConfig:
    """The RL agent's accuracy action and reward shaping (paper Section III, eq. reward_shaping)."""

    eta_min: float = 1.0
    eta_max: float = 1e6
    kappa: float = 5e-6

    def __post_init__(self) -> None:
        lo = _number("agent.eta_min", self.eta_min, ETA)
        if _number("agent.eta_max", self.eta_max, ETA) <= lo:
            raise _out_of_range(
                "agent.eta_max", self.eta_max, f"(agent.eta_min = {lo}, {ETA.high:g}]"
            )
        _number("agent.kappa", self.kappa, KAPPA)


@dataclass(frozen=True)
class PPOConfig:
    """Stable-Baselines3 PPO hyperparameters (rl-baselines3-zoo's block, tuned; DESIGN-NOTES.md).

    What ``PPO.__init__`` would assert (batch_size > 1, n_steps * n_envs > 1) is refused here, and
    so is a batch_size that does not divide n_steps * n_envs, where Stable-Baselines3 only warns
    and then trains on a truncated last mini-batch every epoch.
    """

    total_timesteps: int = 60_000
    # Per-scheme budgets that replace total_timesteps; Traditional's raw, noisy readings need
    # more experience to leave the do-nothing optimum (DESIGN-NOTES.md has the measurements).
    scheme_timesteps: dict[str, int] = field(default_factory=lambda: {"traditional": 200_000})
    n_envs: int = 8
    n_steps: int = 128
    batch_size: int = 256
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.9
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    use_sde: bool = True
    sde_sample_freq: int = 4
    log_std_init: float = 0.0
    net_arch: tuple[int, ...] = (64, 64)
    normalize_observations: bool = True
    normalize_rewards: bool = True
    # Training that evaluates itself (agents/selection.py), for the schemes listed.
    select_schemes: tuple[str, ...] = ()
    select_every: int = 10_000
    select_episodes: int = 100
    select_seed: int = 5000
    select_min_success: float = 0.95
    max_attempts: int = 3

    def __post_init__(self) -> None:
        from reverb_twin.schemes import SCHEME_REGISTRY  # local: schemes import config

        for name in ("total_timesteps", "n_steps", "batch_size", "n_epochs"):
            _integer(f"ppo.{name}", getattr(self, name), COUNT)
        _integer("ppo.n_envs", self.n_envs, N_ENVS)
        rollout = self.n_steps * self.n_envs
        if rollout not in ROLLOUT:
            raise _out_of_range(
                f"ppo.n_steps * ppo.n_envs = {self.n_steps} * {self.n_envs}", rollout, ROLLOUT
            )
        if self.batch_size < 2 or rollout % self.batch_size:
            raise _out_of_range(
                "ppo.batch_size",
                self.batch_size,
                f"a divisor > 1 of ppo.n_steps * ppo.n_envs = {rollout} (Stable-Baselines3 "
                "asserts batch_size > 1, and truncates the last mini-batch of every epoch when "
                "batch_size does not divide n_steps * n_envs)",
            )
        _number("ppo.learning_rate", self.learning_rate, POSITIVE)
        for name in ("gamma", "gae_lambda", "clip_range"):
            _number(f"ppo.{name}", getattr(self, name), UNIT)
        for name in ("ent_coef", "vf_coef", "max_grad_norm"):
            _number(f"ppo.{name}", getattr(self, name), NON_NEGATIVE)
        _table("ppo.scheme_timesteps", self.scheme_timesteps, "{traditional = 200000}")
        for scheme, steps in self.scheme_timesteps.items():
            if scheme not in SCHEME_REGISTRY:
                raise ConfigError(
                    f"ppo.scheme_timesteps.{scheme} names an unknown scheme: allowed "
                    f"{', '.join(SCHEME_REGISTRY)}"
                )
            _integer(f"ppo.scheme_timesteps.{scheme}", steps, COUNT)
        _boolean("ppo.use_sde", self.use_sde)
        _integer("ppo.sde_sample_freq", self.sde_sample_freq, SDE_SAMPLE_FREQ)
        _number("ppo.log_std_init", self.log_std_init)
        arch = _integers("ppo.net_arch", self.net_arch, NET_WIDTH)
        if len(arch) > NET_DEPTH:
            raise ConfigError(
                f"ppo.net_arch has {len(arch)} hidden layers: allowed at most {NET_DEPTH}"
            )
        object.__setattr__(self, "net_arch", arch)
        _boolean("ppo.normalize_observations", self.normalize_observations)
        _boolean("ppo.normalize_rewards", self.normalize_rewards)
        for i, scheme in enumerate(_list("ppo.select_schemes", self.select_schemes, "schemes")):
            if not isinstance(scheme, str) or scheme not in SCHEME_REGISTRY:
                raise ConfigError(
                    f"ppo.select_schemes[{i}] = {_show(scheme)} names no registered scheme: "
                    f"allowed {', '.join(SCHEME_REGISTRY)}"
                )
        object.__setattr__(self, "select_schemes", tuple(self.select_schemes))
        for name in ("select_every", "select_episodes", "max_attempts"):
            _integer(f"ppo.{name}", getattr(self, name), COUNT)
        _integer("ppo.select_seed", self.select_seed, NON_NEGATIVE)
        _number("ppo.select_min_success", self.select_min_success, Range(0.0, 1.0))

    def timesteps_for(self, scheme: str) -> int:
        """The training budget of ``scheme``: its entry in scheme_timesteps, else the default."""
        return self.scheme_timesteps.get(scheme, self.total_timesteps)


def check_power(channel: ChannelConfig, network: NetworkConfig) -> None:
    """Refuse a channel and network for which Lemma 1 gives no finite, positive power.

    The power grows with distance, so it is computed at the network's nearest and farthest SA.
    Each field has its own range; this catches their combinations (a high noise floor, a low
    system gain and a far SA may overflow together) and Azari's formula outside its validity.
    """
    from reverb_twin.channel import required_power  # local: channel imports config

    if network.sensors:
        distances = np.array([s.distance for s in network.sensors])
        near, far = int(np.argmin(distances)), int(np.argmax(distances))
        where = f"network.sensors[{near}].distance, network.sensors[{far}].distance"
        extremes = distances[[near, far]]
    else:
        where = "network.min_distance, network.max_distance"
        extremes = np.array([network.min_distance, network.max_distance])
    try:
        required_power(extremes, channel)
    except ValueError as err:
        fields = ", ".join(f"channel.{k} = {v!r}" for k, v in dataclasses.asdict(channel).items())
        raise ConfigError(
            f"Lemma 1 gives no finite positive power for this channel at the distances of "
            f"{where}: {str(err).rstrip('.')}. The power depends on {fields} and those distances"
        ) from None


@dataclass(frozen=True, kw_only=True)
class Config:
    """A whole experiment. Cross-section checks (sizes that must agree, the plant's state bounds,
    a finite Lemma 1 power) run here. The plant, network and twin sections have no defaults:
    :func:`load_config` gives a plant's default config."""

    plant: PlantConfig
    network: NetworkConfig
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    twin: TwinConfig
    agent: AgentConfig = field(default_factory=AgentConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        from reverb_twin.plants import make_plant  # local: plants import nothing from config

        k = self.plant.state_dim
        for name in ("dt_requirement", "initial_mean", "initial_variance"):
            _vector(f"twin.{name}", getattr(self.twin, name), k)
        plant = make_plant(self.plant.name)
        for i, (mean, lo, hi) in enumerate(
            zip(self.twin.initial_mean, plant.low, plant.high, strict=True)
        ):
            bounds = Range(float(lo), float(hi), reason=f"the state bounds of {self.plant.name}")
            _number(f"twin.initial_mean[{i}]", mean, bounds)
        if not self.network.sensors:
            if len(self.network.sensors_per_feature) != k:
                raise ConfigError(
                    f"network.sensors_per_feature must have {k} entries (one per state feature), "
                    f"got {len(self.network.sensors_per_feature)}"
                )
        for i, spec in enumerate(self.network.sensors):
            if len(spec.H[0]) != k:
                raise ConfigError(
                    f"network.sensors[{i}].H has shape {(len(spec.H), len(spec.H[0]))}, expected "
                    f"(D, K) with K = {k} state features"
                )
            if len(spec.H) != len(self.network.sensors[0].H):
                raise ConfigError(
                    f"network.sensors[{i}].H has D = {len(spec.H)} rows; every SA must report "
                    f"the same D = {len(self.network.sensors[0].H)}"
                )
        check_power(self.channel, self.network)

    # ---------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A plain, JSON-able dict of every field."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def with_overrides(self, overrides: Mapping[str, Any]) -> Config:
        """A copy with dotted fields replaced, e.g. ``{"channel.outage_probability": 1e-3}``."""
        data = self.to_dict()
        for dotted, value in overrides.items():
            if not isinstance(dotted, str):
                raise ConfigError(f"override {_show(dotted)} must be a 'section.field' string")
            section, _, name = dotted.partition(".")
            _reject_unknown("config", {section: None}, set(data))
            if not name:
                raise ConfigError(f"override {dotted!r} must name a field as 'section.field'")
            _reject_unknown(section, {name: None}, set(data[section]))
            data[section][name] = value
        return config_from_dict(data)

    def fingerprint(self, sections: Sequence[str] | None = None) -> str:
        """A short hash of the given sections (all by default), for compatibility checks."""
        data = self.to_dict()
        chosen = {s: data[s] for s in (sections or data)}
        text = json.dumps(chosen, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


_SECTIONS: dict[str, type] = {
    "plant": PlantConfig,
    "network": NetworkConfig,
    "channel": ChannelConfig,
    "twin": TwinConfig,
    "agent": AgentConfig,
    "ppo": PPOConfig,
}


def _reject_unknown(where: str, data: Mapping[str, Any], allowed: set[str]) -> None:
    for key in data:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), sorted(allowed), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"unknown field {where}.{key}{hint} Allowed fields: {', '.join(sorted(allowed))}"
            )


def _tuples(value: Any) -> Any:
    """TOML gives lists; the frozen dataclasses hold tuples so that they hash and compare."""
    if isinstance(value, list | tuple):
        return tuple(_tuples(v) for v in value)
    return value


def config_from_dict(data: Mapping[str, Any]) -> Config:
    """Build a validated :class:`Config` from nested dicts (as TOML gives them)."""
    _reject_unknown("config", data, set(_SECTIONS))
    sections = {}
    for name, cls in _SECTIONS.items():
        values = data.get(name, {})
        if not isinstance(values, Mapping):
            raise ConfigError(f"[{name}] must be a table of fields, got {_show(values)}")
        _reject_unknown(name, values, {f.name for f in dataclasses.fields(cls)})
        required = {
            f.name
            for f in dataclasses.fields(cls)
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        }
        missing = sorted(required - set(values))
        if missing:
            raise ConfigError(
                f"[{name}] is missing {', '.join(f'{name}.{m}' for m in missing)}; a file loaded "
                "with load_config (or --config) is layered on its plant's default config and "
                "need only say what differs"
            )
        sections[name] = cls(**{key: _tuples(value) for key, value in values.items()})
    return Config(**sections)


def paper_config_path() -> Path:
    """The packaged TOML file that holds the paper's set-up (Mountain Car's default config)."""
    return Path(str(resources.files("reverb_twin") / "configs" / "paper.toml"))


DEFAULT_PLANT = "mountain_car"


def plant_config_path(plant: str) -> Path:
    """A plant's default config: its ``default_config``, a file name under the package's
    ``configs/`` or, for a user's plant, a path of its own."""
    from reverb_twin.plants import PLANTS  # local: plants import nothing from config

    _choice("plant.name", plant, sorted(PLANTS))
    name = Path(PLANTS[plant].default_config)
    if name.is_absolute():
        return name
    return Path(str(resources.files("reverb_twin") / "configs")) / name


def _read_toml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ConfigError(f"config file {str(path)!r} cannot be read: {err.strerror}") from None
    except ValueError as err:  # TOMLDecodeError, not UTF-8, or an integer of over 4300 digits
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {err}") from None


def _layer(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``top``'s fields over ``base``'s, section by section (a field replaces, a section merges)."""
    merged = {name: dict(fields) for name, fields in base.items()}
    for name, fields in top.items():
        if isinstance(fields, Mapping) and isinstance(merged.get(name), dict):
            merged[name].update(fields)
        else:
            merged[name] = fields
    return merged


def load_config(
    path: str | Path | Sequence[str | Path] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Config:
    """Load a config in layers: the plant's default config, then the file(s) at ``path`` in
    order (a scenario, then your own: each need only say what differs), then the dotted
    ``overrides``.

    The plant is ``plant.name`` of the overrides, else of the last file that names one, else
    Mountain Car, whose default config is the paper's set-up (``configs/paper.toml``).
    """
    paths = [] if path is None else [path] if isinstance(path, str | Path) else list(path)
    files = [_read_toml(Path(p)) for p in paths]
    plant = (overrides or {}).get("plant.name")
    for data in reversed(files):
        section = data.get("plant", {})
        if plant is None and isinstance(section, Mapping) and "name" in section:
            plant = section["name"]
    plant = DEFAULT_PLANT if plant is None else plant
    if not isinstance(plant, str):
        raise ConfigError(f"plant.name must be a string, got {_show(plant)}")
    layered = _read_toml(plant_config_path(plant))
    for data in files:
        layered = _layer(layered, data)
    config = config_from_dict(layered)
    return config.with_overrides(overrides) if overrides else config


def parse_override(text: str) -> tuple[str, Any]:
    """Parse a command-line ``section.field=value`` (the value is read as TOML)."""
    key, sep, raw = text.partition("=")
    if not sep or "." not in key:
        raise ConfigError(f"override {text!r} must look like section.field=value")
    key = key.strip()
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except tomllib.TOMLDecodeError:
        return key, raw  # a bare word, such as power_method=azari
    except ValueError as err:  # an integer of over 4300 digits
        raise ConfigError(f"{key} = {_show(raw)} is not a value: {err}") from None
    # A value with a newline could define more keys ("1\nw = 2"): then it was no TOML value.
    return key, parsed["v"] if len(parsed) == 1 else raw
