"""Typed, validated configuration of a REVERB experiment.

Each parameter (docs/design.md, 'Parameters') is here, one frozen dataclass per concept. The paper's
set-up is the packaged file ``configs/paper.toml``, where each value carries a comment with its
source. Bad values raise :class:`ConfigError` naming the field and the allowed range or the
expected type, before any work starts; an unknown field is an error too, so a typo cannot pass
silently. The checks across domains (the plant's state bounds, a finite and positive Lemma 1
power, scheme names) are :func:`reverb_twin.core.validation.validate`'s.

>>> cfg = load_config()                                   # the paper's set-up
>>> cfg = cfg.with_overrides({"twin.max_sensors": 5})     # change one field from Python"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from reverb_twin.core.config.checks import (
    COUNT,
    COVARIANCE_ENTRY,
    NON_NEGATIVE,
    POSITIVE,
    SEED,
    UNIT,
    VARIANCE,
    VARIANCE_OR_ZERO,
    ConfigError,
    Matrix,
    Range,
    as_tuples,
    check_boolean,
    check_choice,
    check_covariance,
    check_integer,
    check_integers,
    check_list,
    check_matrix,
    check_names,
    check_number,
    check_table,
    check_vector,
    out_of_range,
    reject_unknown,
    show,
)
from reverb_twin.core.plants import PLANTS, base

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
LOG_STD_INIT = Range(
    -40.0,
    40.0,
    reason="the exploration variance exp(2 log_std_init) must be a finite, positive float32: it "
    "overflows above about 44 and underflows to 0 below about -52",
)
NET_DEPTH = 8


# --------------------------------------------------------------------------------------------
# The sections
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlantConfig:
    """The physical process (docs/design.md, 'Parameters': plant, C_u). No defaults here:
    a plant's numbers live in its default config (``load_config``)."""

    name: str
    process_noise_cov: Matrix
    max_episode_steps: int
    # Multiplies C_u's std (its covariance by the square): one scalar knob for a sweep or a
    # calibration, with C_u's shape and correlation kept. 1.0 leaves C_u as given.
    process_noise_scale: float = 1.0
    # Model mismatch: the true world's physical parameters (the plant's ``nominal`` names them),
    # each drawn per episode, uniform on [low, high]. Empty: the world is the nominal plant. The
    # twin never sees a draw; what it assumes is twin.model_parameters.
    parameter_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_choice("plant.name", self.name, sorted(PLANTS))
        object.__setattr__(self, "parameter_ranges", check_parameter_ranges(self))
        cov = check_covariance("plant.process_noise_cov", self.process_noise_cov, self.state_dim)
        object.__setattr__(self, "process_noise_cov", as_tuples(cov.tolist()))
        check_integer("plant.max_episode_steps", self.max_episode_steps, COUNT)
        largest = float(np.max(np.abs(cov)))
        high = math.sqrt(COVARIANCE_ENTRY.high / largest) if largest > 0 else math.inf
        reason = "process_noise_scale^2 * plant.process_noise_cov needs entries within "
        reason += f"+-{COVARIANCE_ENTRY.high:g}"
        scale_range = Range(0, high, low_open=True, high_open=math.isinf(high), reason=reason)
        check_number("plant.process_noise_scale", self.process_noise_scale, scale_range)

    @property
    def scaled_process_noise_cov(self) -> np.ndarray:
        """C_u as the plant and the twin use it (K, K): process_noise_scale^2 *
        process_noise_cov. The one place the scale is applied."""
        return self.process_noise_scale**2 * np.array(self.process_noise_cov)

    @property
    def state_dim(self) -> int:
        """K, the number of the plant's state features."""
        return base.state_dim(PLANTS[self.name])


def parameter_range(plant: str, name: str) -> Range:
    """The limits of physical parameter ``name`` of plant ``plant`` as a :class:`Range`."""
    low, high = PLANTS[plant].parameter_limits[name]
    return Range(low, high, reason=f"the physical limits of {plant}'s {name}")


def check_parameter_ranges(plant: PlantConfig) -> dict[str, tuple[float, float]]:
    """plant.parameter_ranges as {name: (low, high)}: known names, low <= high, both within the
    parameter's limits."""
    where = "plant.parameter_ranges"
    table = check_table(where, plant.parameter_ranges, "{drag = [0.0, 0.02]}")
    reject_unknown(where, table, tuple(base.nominal_parameters(PLANTS[plant.name])), "parameter")
    ranges = {}
    for name, bounds in table.items():
        allowed = parameter_range(plant.name, name)
        low, high = check_vector(f"{where}.{name}", bounds, 2, allowed)
        if low > high:
            raise ConfigError(f"{where}.{name} = [{low}, {high}] must have low <= high")
        ranges[name] = (low, high)
    return ranges


def check_model_parameters(plant: str, values: Any) -> dict[str, float]:
    """twin.model_parameters as {name: value}: known names of ``plant``, within their limits."""
    where = "twin.model_parameters"
    table = check_table(where, values, "{drag = 0.01}")
    reject_unknown(where, table, tuple(base.nominal_parameters(PLANTS[plant])), "parameter")
    return {
        name: check_number(f"{where}.{name}", value, parameter_range(plant, name))
        for name, value in table.items()
    }


def check_tracked_parameters(plant: str, twin: TwinConfig) -> dict[str, tuple[float, float]]:
    """twin.parameter_variance as {name: (initial variance, random-walk variance per QI)}, one
    entry for each of twin.tracked_parameters (distinct names of ``plant``'s parameters). An
    entry is a number (no random walk) or [initial, walk]; either std is at most the width of
    the parameter's limits, so that the belief stays about physical values."""
    names = check_names("twin.tracked_parameters", twin.tracked_parameters)
    nominal = tuple(base.nominal_parameters(PLANTS[plant]))
    reject_unknown("twin.tracked_parameters", dict.fromkeys(names), nominal, "parameter")
    where = "twin.parameter_variance"
    table = check_table(where, twin.parameter_variance, "{drag = 3.3e-5}")
    for name in table:
        if name not in names:
            raise ConfigError(
                f"{where}.{name} is given but {name!r} is not in twin.tracked_parameters "
                f"(tracked: {list(names)})"
            )
    variances = {}
    for name in names:
        if name not in table:
            raise ConfigError(f"{where}.{name} is missing: each tracked parameter needs one")
        low, high = PLANTS[plant].parameter_limits[name]
        allowed = Range(0, (high - low) ** 2, reason=f"a std within the width of {name}'s limits")
        value = table[name]
        pair = tuple(value) if isinstance(value, list | tuple) else (value, 0.0)
        if len(pair) != 2:
            raise ConfigError(f"{where}.{name} must be a variance or [initial, walk], got {value}")
        initial = check_number(
            f"{where}.{name}", pair[0], dataclasses.replace(allowed, low_open=True)
        )
        variances[name] = (initial, check_number(f"{where}.{name} (walk)", pair[1], allowed))
    return variances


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
        counts = check_integers(
            "network.sensors_per_feature", self.sensors_per_feature, NON_NEGATIVE
        )
        object.__setattr__(self, "sensors_per_feature", counts)
        ranges = check_matrix("network.noise_std_range", self.noise_std_range, allowed=NOISE_STD)
        if (len(ranges), len(ranges[0])) != (len(counts), 2):
            raise ConfigError(
                f"network.noise_std_range has shape {(len(ranges), len(ranges[0]))}, expected "
                f"{(len(counts), 2)}: one [low, high] row per entry of network.sensors_per_feature "
                f"= {show(list(counts))} (one entry per state feature)"
            )
        for i, (lo, hi) in enumerate(ranges):
            if lo > hi:
                raise ConfigError(
                    f"network.noise_std_range[{i}] = {[lo, hi]} is out of range: allowed "
                    "low <= high"
                )
        object.__setattr__(self, "noise_std_range", ranges)
        d_max = check_number("network.max_distance", self.max_distance, DISTANCE)
        if check_number("network.min_distance", self.min_distance, DISTANCE) > d_max:
            raise out_of_range(
                "network.min_distance",
                self.min_distance,
                f"[{DISTANCE.low}, network.max_distance = {d_max}]",
            )
        check_integer("network.layout_seed", self.layout_seed, SEED)
        specs = tuple(
            self._spec(i, s)
            for i, s in enumerate(check_list("network.sensors", self.sensors, "tables"))
        )
        object.__setattr__(self, "sensors", specs)
        if self.n_sensors not in SENSOR_COUNT:
            source = "network.sensors" if specs else "network.sensors_per_feature"
            raise ConfigError(
                f"{source} gives M = {self.n_sensors} sensing agents: allowed M in {SENSOR_COUNT}"
            )
        check_number("network.noise_scale", self.noise_scale, self._noise_scale_range())
        check_number(
            "network.noise_distance_weight", self.noise_distance_weight, NOISE_DISTANCE_WEIGHT
        )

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
        check_table(name, spec, "{H = [[1, 0]], noise_cov = [[0.01]], distance = 5}")
        reject_unknown(name, spec, {"H", "noise_cov", "distance"})
        missing = {"H", "noise_cov", "distance"} - set(spec)
        if missing:
            raise ConfigError(f"{name} is missing {sorted(missing)}")
        H = check_matrix(f"{name}.H", spec["H"], allowed=OBSERVATION_GAIN)
        cov = check_covariance(f"{name}.noise_cov", spec["noise_cov"], len(H))
        if np.linalg.eigvalsh(cov).min() < VARIANCE.low:
            raise ConfigError(
                f"{name}.noise_cov must be positive definite with eigenvalues in {VARIANCE}"
            )
        return SensorSpec(
            H=H,
            noise_cov=as_tuples(cov.tolist()),
            distance=check_number(f"{name}.distance", spec["distance"], DISTANCE),
        )

    @property
    def n_sensors(self) -> int:
        """M, the number of SAs."""
        return len(self.sensors) if self.sensors else sum(self.sensors_per_feature)


@dataclass(frozen=True)
class ChannelConfig:
    """Uplink channel and Lemma 1 (paper Table I; path loss: docs/design.md, 'Parameters')."""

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
        w = check_number("channel.bandwidth_hz", self.bandwidth_hz, BANDWIDTH)
        check_number("channel.noise_power_dbm", self.noise_power_dbm, NOISE_POWER_DBM)
        check_number("channel.rician_factor_db", self.rician_factor_db, RICIAN_FACTOR_DB)
        check_number("channel.outage_probability", self.outage_probability, OUTAGE_PROBABILITY)
        tau = check_number("channel.max_latency_s", self.max_latency_s, POSITIVE)
        bits = check_number("channel.packet_bits", self.packet_bits, POSITIVE)
        check_number("channel.system_gain", self.system_gain, SYSTEM_GAIN)
        check_number("channel.path_loss_exponent", self.path_loss_exponent, PATH_LOSS_EXPONENT)
        check_choice("channel.power_method", self.power_method, ("exact", "azari"))
        if self.max_power_w == math.inf:  # one spelling of "no limit", so configs compare equal
            object.__setattr__(self, "max_power_w", None)
        if self.max_power_w is not None:
            check_number("channel.max_power_w", self.max_power_w, MAX_POWER)
        if bits / (tau * w) not in SPECTRAL_EFFICIENCY:
            raise out_of_range(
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
    # alpha of eq. scheduling_problema, for the `energy` scheme only
    # (reverb_twin.core.scheduling.energy).
    energy_weight: float = DEFAULT_ENERGY_WEIGHT
    # The twin's model (a robust belief): the physical parameters it assumes (the rest nominal),
    # and the covariance of its one-QI model error (K, K), which its EKF adds to C_u to cover
    # what the model gets wrong: Q = C_u + model_error_cov. None: no error (an exact model).
    model_parameters: dict[str, float] = field(default_factory=dict)
    model_error_cov: Matrix | None = None
    # Parameter tracking (an augmented-state EKF, reverb_twin.core.tracking): the physical
    # parameters the twin estimates from its readings, starting each episode at its model's
    # value, and per parameter the initial variance of that belief, or [initial, random-walk
    # variance per QI] so that it can follow slow changes. Empty: the robust belief alone.
    tracked_parameters: tuple[str, ...] = ()
    parameter_variance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_vector("twin.dt_requirement", self.dt_requirement, allowed=VARIANCE)
        check_integer("twin.max_sensors (C)", self.max_sensors, COUNT)
        check_number("twin.energy_weight", self.energy_weight, ENERGY_WEIGHT)
        check_vector("twin.initial_mean", self.initial_mean)
        check_vector("twin.initial_variance", self.initial_variance, allowed=VARIANCE_OR_ZERO)


@dataclass(frozen=True)
class AgentConfig:
    """The RL agent's accuracy action and reward shaping (paper Section III, eq. reward_shaping)."""

    eta_min: float = 1.0
    eta_max: float = 1e6
    kappa: float = 5e-6

    def __post_init__(self) -> None:
        lo = check_number("agent.eta_min", self.eta_min, ETA)
        if check_number("agent.eta_max", self.eta_max, ETA) <= lo:
            raise out_of_range(
                "agent.eta_max", self.eta_max, f"(agent.eta_min = {lo}, {ETA.high:g}]"
            )
        check_number("agent.kappa", self.kappa, KAPPA)


@dataclass(frozen=True)
class PPOConfig:
    """Stable-Baselines3 PPO hyperparameters, tuned (docs/design.md, 'Environments and agents').

    What ``PPO.__init__`` would assert (batch_size > 1, n_steps * n_envs > 1) is refused here, and
    so is a batch_size that does not divide n_steps * n_envs, where Stable-Baselines3 only warns
    and then trains on a truncated last mini-batch every epoch.
    """

    total_timesteps: int = 60_000
    # Per-scheme budgets that replace total_timesteps; Traditional's raw, noisy readings need
    # more experience to leave the do-nothing optimum (docs/design.md, 'A calibrated scenario').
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
    # A curriculum over the model mismatch (agents/curriculum.py): the training world's
    # parameter ranges widen from the twin's model to plant.parameter_ranges over this many
    # timesteps. 0: none, the full ranges from the start.
    curriculum_timesteps: int = 0

    def __post_init__(self) -> None:
        for name in ("total_timesteps", "n_steps", "batch_size", "n_epochs"):
            check_integer(f"ppo.{name}", getattr(self, name), COUNT)
        check_integer("ppo.n_envs", self.n_envs, N_ENVS)
        rollout = self.n_steps * self.n_envs
        if rollout not in ROLLOUT:
            raise out_of_range(
                f"ppo.n_steps * ppo.n_envs = {self.n_steps} * {self.n_envs}", rollout, ROLLOUT
            )
        if self.batch_size < 2 or rollout % self.batch_size:
            raise out_of_range(
                "ppo.batch_size",
                self.batch_size,
                f"a divisor > 1 of ppo.n_steps * ppo.n_envs = {rollout} (Stable-Baselines3 "
                "asserts batch_size > 1, and truncates the last mini-batch of every epoch when "
                "batch_size does not divide n_steps * n_envs)",
            )
        check_number("ppo.learning_rate", self.learning_rate, POSITIVE)
        for name in ("gamma", "gae_lambda", "clip_range"):
            check_number(f"ppo.{name}", getattr(self, name), UNIT)
        for name in ("ent_coef", "vf_coef", "max_grad_norm"):
            check_number(f"ppo.{name}", getattr(self, name), NON_NEGATIVE)
        check_table("ppo.scheme_timesteps", self.scheme_timesteps, "{traditional = 200000}")
        for scheme, steps in self.scheme_timesteps.items():
            check_integer(f"ppo.scheme_timesteps.{scheme}", steps, COUNT)
        check_boolean("ppo.use_sde", self.use_sde)
        check_integer("ppo.sde_sample_freq", self.sde_sample_freq, SDE_SAMPLE_FREQ)
        check_number("ppo.log_std_init", self.log_std_init, LOG_STD_INIT)
        arch = check_integers("ppo.net_arch", self.net_arch, NET_WIDTH)
        if len(arch) > NET_DEPTH:
            raise ConfigError(
                f"ppo.net_arch has {len(arch)} hidden layers: allowed at most {NET_DEPTH}"
            )
        object.__setattr__(self, "net_arch", arch)
        check_boolean("ppo.normalize_observations", self.normalize_observations)
        check_boolean("ppo.normalize_rewards", self.normalize_rewards)
        check_list("ppo.select_schemes", self.select_schemes, "schemes")
        object.__setattr__(self, "select_schemes", tuple(self.select_schemes))
        for name in ("select_every", "select_episodes", "max_attempts"):
            check_integer(f"ppo.{name}", getattr(self, name), COUNT)
        check_integer("ppo.select_seed", self.select_seed, SEED)
        check_integer("ppo.curriculum_timesteps", self.curriculum_timesteps, NON_NEGATIVE)
        check_number("ppo.select_min_success", self.select_min_success, Range(0.0, 1.0))

    def timesteps_for(self, scheme: str) -> int:
        """The training budget of ``scheme``: its entry in scheme_timesteps, else the default."""
        return self.scheme_timesteps.get(scheme, self.total_timesteps)


@dataclass(frozen=True, kw_only=True)
class Config:
    """A whole experiment. The sizes that the sections must agree on (K, the plant's state
    features) are checked here; the checks that need a model or a registry (the plant's state
    bounds, a finite Lemma 1 power, scheme names) are
    :func:`reverb_twin.core.validation.validate`'s, which :func:`load_config` and the twin run.
    The plant, network and twin sections have no defaults: :func:`load_config` gives a plant's
    default config."""

    plant: PlantConfig
    network: NetworkConfig
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    twin: TwinConfig
    agent: AgentConfig = field(default_factory=AgentConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        k = self.plant.state_dim
        for name in ("dt_requirement", "initial_mean", "initial_variance"):
            check_vector(f"twin.{name}", getattr(self.twin, name), k)
        model = check_model_parameters(self.plant.name, self.twin.model_parameters)
        object.__setattr__(self.twin, "model_parameters", model)
        if self.twin.model_error_cov is not None:
            cov = check_covariance("twin.model_error_cov", self.twin.model_error_cov, k)
            # Zeros are no error: one spelling of the exact model, so that configs compare equal.
            exact = not cov.any()
            object.__setattr__(
                self.twin, "model_error_cov", None if exact else as_tuples(cov.tolist())
            )
        tracked = check_tracked_parameters(self.plant.name, self.twin)
        object.__setattr__(self.twin, "tracked_parameters", tuple(tracked))
        object.__setattr__(self.twin, "parameter_variance", tracked)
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

    @property
    def model_process_noise_cov(self) -> np.ndarray:
        """Q (K, K), the process noise the twin's EKF assumes: the plant's (scaled) C_u plus
        twin.model_error_cov, if any."""
        if self.twin.model_error_cov is None:
            return self.plant.scaled_process_noise_cov
        return self.plant.scaled_process_noise_cov + np.array(self.twin.model_error_cov)

    # ---------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A plain, JSON-able dict of every field."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def with_overrides(self, overrides: Mapping[str, Any]) -> Config:
        """A copy with dotted fields replaced, e.g. ``{"channel.outage_probability": 1e-3}``."""
        data = self.to_dict()
        for dotted, value in overrides.items():
            if not isinstance(dotted, str):
                raise ConfigError(f"override {show(dotted)} must be a 'section.field' string")
            section, _, name = dotted.partition(".")
            reject_unknown("config", {section: None}, set(data))
            if not name:
                raise ConfigError(f"override {dotted!r} must name a field as 'section.field'")
            reject_unknown(section, {name: None}, set(data[section]))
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


def config_from_dict(data: Mapping[str, Any]) -> Config:
    """Build a validated :class:`Config` from nested dicts (as TOML gives them)."""
    reject_unknown("config", data, set(_SECTIONS))
    sections = {}
    for name, cls in _SECTIONS.items():
        values = data.get(name, {})
        if not isinstance(values, Mapping):
            raise ConfigError(f"[{name}] must be a table of fields, got {show(values)}")
        reject_unknown(name, values, {f.name for f in dataclasses.fields(cls)})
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
        sections[name] = cls(**{key: as_tuples(value) for key, value in values.items()})
    return Config(**sections)
