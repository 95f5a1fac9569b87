"""Typed, validated configuration of a REVERB experiment.

Every parameter of DESIGN.md's table lives here, in one frozen dataclass per concept. The paper's
set-up is the packaged file ``configs/paper.toml``, where each value carries a comment with its
source. Bad values raise :class:`ConfigError` naming the field and the allowed range, before any
work starts; an unknown field is an error too, so a typo cannot pass silently.

>>> cfg = load_config()                                   # the paper's set-up
>>> cfg = cfg.with_overrides({"twin.max_sensors": 5})     # change one field from Python
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

Matrix = tuple[tuple[float, ...], ...]

SCHEMES = ("reverb", "perfect", "cost", "error", "traditional")
"""The five schemes of the paper's Section V (DESIGN.md, 'Schemes')."""


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of its allowed range."""


# --------------------------------------------------------------------------------------------
# Small validators: each names the field and the allowed range in its message.
# --------------------------------------------------------------------------------------------
def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return value


def _positive(name: str, value: Any) -> float:
    value = _number(name, value)
    if value <= 0:
        raise ConfigError(f"{name} = {value!r} is out of range: allowed (0, inf)")
    return value


def _integer(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{name} = {value!r} is out of range: allowed [{minimum}, inf)")
    return value


def _open_unit(name: str, value: Any) -> float:
    value = _number(name, value)
    if not 0.0 < value < 1.0:
        raise ConfigError(f"{name} = {value!r} is out of range: allowed (0, 1)")
    return value


def _vector(name: str, value: Any, length: int | None = None) -> tuple[float, ...]:
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise ConfigError(f"{name} must be a list of numbers, got {value!r}")
    out = tuple(_number(f"{name}[{i}]", v) for i, v in enumerate(value))
    if length is not None and len(out) != length:
        raise ConfigError(
            f"{name} must have {length} entries (one per state feature), got {len(out)}"
        )
    return out


def _matrix(name: str, value: Any, shape: tuple[int, int] | None = None) -> Matrix:
    if isinstance(value, str) or not isinstance(value, Sequence) or not value:
        raise ConfigError(f"{name} must be a non-empty list of rows, got {value!r}")
    rows = tuple(_vector(f"{name}[{i}]", row) for i, row in enumerate(value))
    if len({len(r) for r in rows}) != 1:
        raise ConfigError(f"{name} must be rectangular, got row lengths {[len(r) for r in rows]}")
    got = (len(rows), len(rows[0]))
    if shape is not None and got != shape:
        raise ConfigError(f"{name} has shape {got}, expected {shape}")
    return rows


def check_covariance(name: str, matrix: Any, size: int | None = None) -> np.ndarray:
    """Validate a covariance: square, symmetric and positive semi-definite."""
    rows = _matrix(name, matrix)
    cov = np.array(rows, dtype=np.float64)
    n = cov.shape[0]
    if cov.shape != (n, n) or (size is not None and n != size):
        want = f"({size}, {size})" if size is not None else "square"
        raise ConfigError(f"{name} has shape {cov.shape}, expected {want}")
    scale = max(float(np.max(np.abs(cov))), np.finfo(float).tiny)
    if not np.allclose(cov, cov.T, rtol=0.0, atol=1e-12 * scale):
        raise ConfigError(f"{name} must be symmetric, got {rows}")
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
    """The physical process (DESIGN.md table: 'plant', 'process noise C_u')."""

    name: str = "mountain_car"
    process_noise_cov: Matrix = ((1e-6, 5e-8), (5e-8, 1e-8))
    max_episode_steps: int = 999

    def __post_init__(self) -> None:
        from reverb_twin.plants import PLANTS  # local: plants import nothing from config

        if self.name not in PLANTS:
            raise ConfigError(f"plant.name = {self.name!r} is unknown: allowed {sorted(PLANTS)}")
        k = PLANTS[self.name].state_dim
        object.__setattr__(
            self, "process_noise_cov", _matrix("plant.process_noise_cov", self.process_noise_cov)
        )
        check_covariance("plant.process_noise_cov", self.process_noise_cov, k)
        _integer("plant.max_episode_steps", self.max_episode_steps, 1)

    @property
    def state_dim(self) -> int:
        from reverb_twin.plants import PLANTS

        return PLANTS[self.name].state_dim


@dataclass(frozen=True)
class SensorSpec:
    """One explicitly given sensing agent: o_m = H_m s + w_m, w_m ~ N(0, C_w_m), at distance d_m."""

    H: Matrix
    noise_cov: Matrix
    distance: float


@dataclass(frozen=True)
class NetworkConfig:
    """The SA network. Either drawn at random (the default) or listed in ``sensors``."""

    sensors_per_feature: tuple[int, ...] = (10, 10)
    noise_std_range: Matrix = ((0.01, 0.1), (0.001, 0.01))
    max_distance: float = 20.0
    min_distance: float = 1.0
    layout_seed: int = 2024
    sensors: tuple[SensorSpec, ...] = ()

    def __post_init__(self) -> None:
        counts = tuple(
            _integer(f"network.sensors_per_feature[{i}]", c, 0)
            for i, c in enumerate(self.sensors_per_feature)
        )
        object.__setattr__(self, "sensors_per_feature", counts)
        ranges = _matrix("network.noise_std_range", self.noise_std_range)
        if (len(ranges), len(ranges[0])) != (len(counts), 2):
            raise ConfigError(
                f"network.noise_std_range has shape {(len(ranges), len(ranges[0]))}, expected "
                f"{(len(counts), 2)}: one [low, high] row per entry of network.sensors_per_feature "
                f"= {list(counts)} (one entry per state feature)"
            )
        for i, (lo, hi) in enumerate(ranges):
            if not 0 < lo <= hi:
                raise ConfigError(
                    f"network.noise_std_range[{i}] = {[lo, hi]} is out of range: "
                    "allowed 0 < low <= high"
                )
        object.__setattr__(self, "noise_std_range", ranges)
        _positive("network.max_distance", self.max_distance)
        d_min = _positive("network.min_distance", self.min_distance)
        if d_min > self.max_distance:
            raise ConfigError(
                f"network.min_distance = {d_min} is out of range: allowed (0, max_distance = "
                f"{self.max_distance}]"
            )
        _integer("network.layout_seed", self.layout_seed, 0)
        object.__setattr__(
            self, "sensors", tuple(self._spec(i, s) for i, s in enumerate(self.sensors))
        )
        if self.n_sensors < 1:
            raise ConfigError(
                f"network.sensors_per_feature = {list(counts)} gives M = 0 sensing agents (and "
                "network.sensors is empty): allowed M >= 1"
            )

    @staticmethod
    def _spec(index: int, spec: Any) -> SensorSpec:
        name = f"network.sensors[{index}]"
        if isinstance(spec, SensorSpec):
            spec = dataclasses.asdict(spec)
        if not isinstance(spec, Mapping):
            raise ConfigError(f"{name} must be a table with H, noise_cov and distance")
        _reject_unknown(name, spec, {"H", "noise_cov", "distance"})
        missing = {"H", "noise_cov", "distance"} - set(spec)
        if missing:
            raise ConfigError(f"{name} is missing {sorted(missing)}")
        H = _matrix(f"{name}.H", spec["H"])
        cov = check_covariance(f"{name}.noise_cov", spec["noise_cov"], len(H))
        if np.linalg.eigvalsh(cov).min() <= 0:
            raise ConfigError(
                f"{name}.noise_cov must be positive definite (allowed eigenvalues > 0)"
            )
        return SensorSpec(
            H=H,
            noise_cov=_matrix(f"{name}.noise_cov", spec["noise_cov"]),
            distance=_positive(f"{name}.distance", spec["distance"]),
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

    def __post_init__(self) -> None:
        _positive("channel.bandwidth_hz", self.bandwidth_hz)
        _number("channel.noise_power_dbm", self.noise_power_dbm)
        g_db = _number("channel.rician_factor_db", self.rician_factor_db)
        try:
            g = 10 ** (g_db / 10)
        except OverflowError:  # Python floats raise rather than give inf
            raise ConfigError(
                f"channel.rician_factor_db = {g_db!r} is out of range: 10^(G/10) overflows "
                "(allowed below about 3000 dB)"
            ) from None
        _positive("channel.rician_factor (10^(rician_factor_db/10))", g)
        _open_unit("channel.outage_probability", self.outage_probability)
        _positive("channel.max_latency_s", self.max_latency_s)
        _positive("channel.packet_bits", self.packet_bits)
        _positive("channel.system_gain", self.system_gain)
        _positive("channel.path_loss_exponent", self.path_loss_exponent)
        if self.power_method not in ("exact", "azari"):
            raise ConfigError(
                f"channel.power_method = {self.power_method!r} is unknown: allowed 'exact', 'azari'"
            )

    @property
    def rician_factor(self) -> float:
        """G on the linear scale."""
        return 10 ** (self.rician_factor_db / 10)

    @property
    def noise_power_w(self) -> float:
        """W * N0, the noise power over the bandwidth, in watts."""
        return 10 ** (self.noise_power_dbm / 10) * 1e-3


@dataclass(frozen=True)
class TwinConfig:
    """The DT: requirement xi^2, capacity C and the initial belief."""

    dt_requirement: tuple[float, ...] = (0.01, 0.001)
    max_sensors: int = 10
    initial_mean: tuple[float, ...] = (-0.5, 0.0)
    initial_variance: tuple[float, ...] = (0.0033333333333333335, 1e-8)  # var of U[-0.6, -0.4]

    def __post_init__(self) -> None:
        for i, v in enumerate(_vector("twin.dt_requirement", self.dt_requirement)):
            _positive(f"twin.dt_requirement[{i}] (a variance xi^2)", v)
        _integer("twin.max_sensors (C)", self.max_sensors, 1)
        _vector("twin.initial_mean", self.initial_mean)
        for i, v in enumerate(_vector("twin.initial_variance", self.initial_variance)):
            if _number(f"twin.initial_variance[{i}]", v) < 0:
                raise ConfigError(
                    f"twin.initial_variance[{i}] = {v} is out of range: allowed [0, inf)"
                )


@dataclass(frozen=True)
class AgentConfig:
    """The RL agent's accuracy action and reward shaping (paper Section III, eq. reward_shaping)."""

    eta_min: float = 1.0
    eta_max: float = 1e6
    kappa: float = 5e-6

    def __post_init__(self) -> None:
        lo = _positive("agent.eta_min", self.eta_min)
        if _positive("agent.eta_max", self.eta_max) <= lo:
            raise ConfigError(
                f"agent.eta_max = {self.eta_max} is out of range: allowed (eta_min = {lo}, inf)"
            )
        if _number("agent.kappa", self.kappa) < 0:
            raise ConfigError(f"agent.kappa = {self.kappa} is out of range: allowed [0, inf)")


@dataclass(frozen=True)
class PPOConfig:
    """Stable-Baselines3 PPO hyperparameters (rl-baselines3-zoo's block, tuned; DESIGN-NOTES.md)."""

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

    def __post_init__(self) -> None:
        for name in ("total_timesteps", "n_envs", "n_steps", "batch_size", "n_epochs"):
            _integer(f"ppo.{name}", getattr(self, name), 1)
        _positive("ppo.learning_rate", self.learning_rate)
        for name in ("gamma", "gae_lambda", "clip_range"):
            value = _number(f"ppo.{name}", getattr(self, name))
            if not 0 < value <= 1:
                raise ConfigError(f"ppo.{name} = {value} is out of range: allowed (0, 1]")
        for name in ("ent_coef", "vf_coef", "max_grad_norm"):
            if _number(f"ppo.{name}", getattr(self, name)) < 0:
                raise ConfigError(f"ppo.{name} is out of range: allowed [0, inf)")
        if not isinstance(self.scheme_timesteps, Mapping):
            raise ConfigError("ppo.scheme_timesteps must be a table such as {traditional = 200000}")
        for scheme, steps in self.scheme_timesteps.items():
            if scheme not in SCHEMES:
                raise ConfigError(
                    f"ppo.scheme_timesteps.{scheme} names an unknown scheme: allowed {SCHEMES}"
                )
            _integer(f"ppo.scheme_timesteps.{scheme}", steps, 1)
        _integer("ppo.sde_sample_freq", self.sde_sample_freq, -1)
        _number("ppo.log_std_init", self.log_std_init)
        for i, width in enumerate(self.net_arch):
            _integer(f"ppo.net_arch[{i}]", width, 1)

    def timesteps_for(self, scheme: str) -> int:
        """The training budget of ``scheme``: its entry in scheme_timesteps, else the default."""
        return self.scheme_timesteps.get(scheme, self.total_timesteps)


@dataclass(frozen=True)
class Config:
    """A whole experiment. Cross-section checks (sizes that must agree) run here."""

    plant: PlantConfig = field(default_factory=PlantConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    twin: TwinConfig = field(default_factory=TwinConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        k = self.plant.state_dim
        for name in ("dt_requirement", "initial_mean", "initial_variance"):
            _vector(f"twin.{name}", getattr(self.twin, name), k)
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

    # ---------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A plain, JSON-able dict of every field."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def with_overrides(self, overrides: Mapping[str, Any]) -> Config:
        """A copy with dotted fields replaced, e.g. ``{"channel.outage_probability": 1e-3}``."""
        data = self.to_dict()
        for dotted, value in overrides.items():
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
            close = difflib.get_close_matches(key, sorted(allowed), n=1)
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
            raise ConfigError(f"[{name}] must be a table of fields, got {values!r}")
        _reject_unknown(name, values, {f.name for f in dataclasses.fields(cls)})
        kwargs = {}
        for key, value in values.items():
            kwargs[key] = tuple(value) if key == "sensors" else _tuples(value)
        sections[name] = cls(**kwargs)
    return Config(**sections)


def paper_config_path() -> Path:
    """The packaged TOML file that holds the paper's set-up."""
    return Path(str(resources.files("reverb_twin") / "configs" / "paper.toml"))


def load_config(
    path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> Config:
    """Load a TOML config (the paper's set-up by default) and apply dotted overrides."""
    path = Path(path) if path is not None else paper_config_path()
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {err}") from None
    config = config_from_dict(data)
    return config.with_overrides(overrides) if overrides else config


def parse_override(text: str) -> tuple[str, Any]:
    """Parse a command-line ``section.field=value`` (the value is read as TOML)."""
    key, sep, raw = text.partition("=")
    if not sep or "." not in key:
        raise ConfigError(f"override {text!r} must look like section.field=value")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word, such as power_method=azari
    return key.strip(), value
