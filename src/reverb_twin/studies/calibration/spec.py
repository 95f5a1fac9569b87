"""A calibration's spec (``SPEC.toml``): which config fields to fit, to which paper figures.

::

    base = "scenario.toml"           # optional config file(s), layered as everywhere
    controller = "perfect-policy"    # or "heuristic" (CONTROLLERS)
    runs = 200                       # Monte Carlo runs per scheme per trial
    eval_seed = 1000                 # every trial runs the same runs (common random numbers)
    trials = 100                     # trials of the search (--trials overrides it)
    sampler_seed = 0                 # seeds Optuna's TPE sampler
    startup_trials = 10              # TPE's random trials before it models (optional)
    sensitivity_points = 5           # values per parameter in the sensitivity scan (0: none)

    [set]                            # fixed overrides, as a sweep's
    "plant.max_episode_steps" = 999

    [parameters."channel.path_loss_exponent"]
    low = 2.0
    high = 4.0                       # optional: log = true, integer = true

    [parameters."network.noise_std_range.1.0"]   # a list's element: row 1, column 0
    low = 0.001
    high = 0.05
    log = true

    [[targets]]
    scheme = "traditional"
    metric = "steps"                 # a summary metric (metrics.summary_metrics)
    value = 1.932                    # the paper's figure: here 143 / 74
    relative_to = "perfect"          # optional: the target is the ratio of the two means
    weight = 1.0                     # optional

A parameter names a config field as ``section.field``, or an element of a list field by its
indices after it (``network.noise_std_range.1.0`` is row 1, column 0; ``.0`` of a vector is
its first entry). Two parameters on the ends of one noise range should have ranges that do not
overlap: a trial whose config is refused (low above high) fails and is recorded as failed.

Everything is checked before any work starts, by the one checker of every input
(:mod:`reverb_twin.core.config.checks`), with one-line errors that name the spec file and the
field (:class:`~reverb_twin.studies.specs.SpecError`, exit code 2 on the command line):
unknown keys, values out of range, an unknown scheme or metric, REVERB as a target (its figures
are the out-of-sample prediction), a controller that cannot act for a target's scheme, and the
config with every parameter at its low, and at its high.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from reverb_twin.agents.resolver import (
    ControllerSource,
    read_policy,
    resolve_controller,
    source_named,
)
from reverb_twin.agents.transport import PolicyBytes
from reverb_twin.core.config.checks import (
    COUNT,
    LEGACY_SEED,
    NON_NEGATIVE,
    POSITIVE,
    REAL,
    SEED,
    ConfigError,
    Range,
    check_boolean,
    check_choice,
    check_file,
    check_integer,
    check_number,
    out_of_range,
    reject_unknown,
)
from reverb_twin.core.config.schema import Config
from reverb_twin.core.loading import load_config
from reverb_twin.core.validation import check_scheme_name
from reverb_twin.stats.metrics import summary_metrics
from reverb_twin.studies import specs
from reverb_twin.studies.sweep.spec import plant_features

KEYS = (
    "base",
    "set",
    "parameters",
    "targets",
    "controller",
    "policy",
    "runs",
    "eval_seed",
    "trials",
    "sampler_seed",
    "startup_trials",
    "sensitivity_points",
)
"""The keys a calibration spec may hold."""
CONTROLLERS = ("heuristic", "perfect-policy")
"""The controllers a calibration spec may name: the energy-pumping heuristic, or the Perfect
policy acting on each scheme's own state part (the shipped one, or the spec's ``policy`` file).
No policy is retrained per trial: the trials measure what the sensing does to each scheme with
the control held fixed (:mod:`reverb_twin.agents.resolver`)."""
FLAGS = ("log", "integer")
PARAMETER_KEYS = ("low", "high", *FLAGS)
TARGET_KEYS = ("scheme", "metric", "value", "relative_to", "weight")
NOT_A_TARGET = "reverb"
"""REVERB's figures are what the calibrated scenario predicts: never fitted."""


@dataclass(frozen=True)
class Parameter:
    """One fitted value: the config field (or list element) ``name``, searched over
    [low, high], on a log scale if ``log``, as an integer if ``integer``."""

    name: str
    low: float
    high: float
    log: bool = False
    integer: bool = False

    @property
    def field(self) -> str:
        """The dotted config field, without element indices."""
        return ".".join(self.name.split(".")[:2])

    @property
    def indices(self) -> tuple[int, ...]:
        """The element's indices in the field's value (() for the whole field)."""
        return tuple(int(i) for i in self.name.split(".")[2:])


@dataclass(frozen=True)
class Target:
    """A paper figure: the mean of ``metric`` over ``scheme``'s runs, or its ratio to
    ``relative_to``'s mean, should be ``value``."""

    scheme: str
    metric: str
    value: float
    relative_to: str | None = None
    weight: float = 1.0

    @property
    def label(self) -> str:
        """How tables and figures name the target, e.g. ``traditional/perfect steps``."""
        schemes = self.scheme if self.relative_to is None else f"{self.scheme}/{self.relative_to}"
        return f"{schemes} {self.metric}"


@dataclass(frozen=True)
class CalibrationSpec:
    """A parsed and checked calibration spec."""

    path: Path
    base: tuple[Path, ...]
    overrides: dict[str, Any]  # [set]
    parameters: tuple[Parameter, ...]
    targets: tuple[Target, ...]
    controller: str
    policy: Path | None  # the perfect-policy controller's file; None: the shipped one
    runs: int
    eval_seed: int
    trials: int
    sampler_seed: int
    startup_trials: int
    sensitivity_points: int

    @property
    def schemes(self) -> tuple[str, ...]:
        """The schemes the targets need, in the order they first appear."""
        names = [t.scheme for t in self.targets]
        names += [t.relative_to for t in self.targets if t.relative_to is not None]
        return tuple(dict.fromkeys(names))

    @property
    def base_config(self) -> Config:
        """The base config with [set]: what every trial starts from."""
        return load_config(self.base, self.overrides)

    def config_at(self, values: Mapping[str, float]) -> Config:
        """The config of a trial: the base config with [set], then each parameter's value
        (``values`` by parameter name; a parameter left out keeps its base value). Raises
        :class:`~reverb_twin.core.config.checks.ConfigError` for a refused combination."""
        data = self.base_config.to_dict()
        overrides: dict[str, Any] = {}
        for p in self.parameters:
            if p.name not in values:
                continue
            value = int(values[p.name]) if p.integer else float(values[p.name])
            if not p.indices:
                overrides[p.field] = value
                continue
            section, field = p.field.split(".")
            whole = overrides.setdefault(p.field, copy.deepcopy(data[section][field]))
            *outer, last = p.indices
            for i in outer:
                whole = whole[i]
            whole[last] = value
        return load_config(self.base, {**self.overrides, **overrides})

    def resolved(self) -> dict[str, Any]:
        """The spec as ``calibration.json`` and the study record it."""
        policy = self.controller_bytes()
        return {
            "path": str(self.path.resolve()),
            "base": [str(p.resolve()) for p in self.base],
            "set": self.overrides,
            "parameters": [vars(p) for p in self.parameters],
            "targets": [vars(t) for t in self.targets],
            "controller": self.controller,
            "policy": None if self.policy is None else str(self.policy.resolve()),
            "policy_sha256": None if policy is None else policy.digest,
            "runs": self.runs,
            "eval_seed": self.eval_seed,
            "sampler_seed": self.sampler_seed,
            "startup_trials": self.startup_trials,
            "sensitivity_points": self.sensitivity_points,
        }

    def identity(self) -> dict[str, Any]:
        """What makes two studies the same search (``trials`` may grow on --resume; the
        spec file may move)."""
        return {k: v for k, v in self.resolved().items() if k not in ("path", "policy")}

    @property
    def plant(self) -> str:
        """The plant of the spec's base config."""
        return self.base_config.plant.name

    @property
    def source(self) -> ControllerSource:
        """Where every scheme's controller comes from."""
        return source_named(self.controller, self.policy, CONTROLLERS)

    def controller_bytes(self) -> PolicyBytes | None:
        """The policy every scheme acts with, read now (a changed file is another search);
        None for the heuristic."""
        return read_policy(self.source, self.plant)


def _policy(spec_path: Path, controller: str, value: Any) -> Path | None:
    """The perfect-policy controller's policy file, relative to the spec's folder: naming one
    keeps a calibration reproducible when the shipped policy is retrained."""
    if value is None:
        return None
    if controller != "perfect-policy":
        raise ConfigError("policy is for controller = 'perfect-policy' only")
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"policy must be a policy file name, got {value!r}")
    return check_file(spec_path.parent / value, "policy file", "policy")


# --- reading ------------------------------------------------------------------------------------
def load_calibration_spec(path: str | Path) -> CalibrationSpec:
    """Read and check the spec at ``path``. Raises :class:`~reverb_twin.studies.specs.SpecError`."""
    path = Path(path)
    where = str(path)
    data = specs.read_spec(path, "calibration spec")
    with specs.spec_errors(where):
        reject_unknown("", data, KEYS, "key")
        controller = check_choice(
            "controller", data.get("controller", "perfect-policy"), CONTROLLERS
        )
        spec = CalibrationSpec(
            path=path,
            base=specs.base_files(path, data.get("base", [])),
            overrides=specs.dotted_fields("set", data.get("set", {})),
            parameters=_parameters(data.get("parameters")),
            targets=_targets(data.get("targets")),
            controller=controller,
            policy=_policy(path, controller, data.get("policy")),
            runs=_integer(data, "runs", 200),
            eval_seed=_integer(data, "eval_seed", 1000, SEED),
            trials=_integer(data, "trials", 100),
            sampler_seed=_integer(data, "sampler_seed", 0, LEGACY_SEED),
            startup_trials=_integer(data, "startup_trials", 10),
            sensitivity_points=_integer(data, "sensitivity_points", 5, NON_NEGATIVE),
        )
    _check_configs(spec)
    return spec


def _integer(data: Mapping[str, Any], key: str, default: int, allowed: Range = COUNT) -> int:
    """The integer ``data[key]`` (``default`` where it is left out), within ``allowed``."""
    return check_integer(key, data.get(key, default), allowed)


def _leaves(prefix: str, table: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """The parameter tables under ``table`` by dotted name. TOML reads an unquoted
    ``[parameters.channel.path_loss_exponent]`` as nested tables: a table holding any of
    :data:`PARAMETER_KEYS` is a parameter, any other is a level of its name."""
    found = []
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and not set(value) & set(PARAMETER_KEYS):
            found += _leaves(name, value)
        else:
            found.append((name, value))
    return found


def _parameters(table: Any) -> tuple[Parameter, ...]:
    if not isinstance(table, dict) or not table:
        raise ConfigError(
            "parameters must be a non-empty table such as "
            '[parameters."channel.path_loss_exponent"] with low and high'
        )
    parameters = []
    for name, entry in _leaves("", table):
        at = f"parameters.{name}"
        if not isinstance(entry, dict):
            raise ConfigError(f"{at} must be a table with low and high")
        reject_unknown(at, entry, PARAMETER_KEYS, "key")
        parts = name.split(".")
        if len(parts) < 2 or not all(p.isdigit() for p in parts[2:]):
            raise ConfigError(
                f"{at} must name a field as 'section.field', then any element indices, e.g. "
                "network.noise_std_range.1.0"
            )
        flags = {flag: check_boolean(f"{at}.{flag}", entry.get(flag, False)) for flag in FLAGS}
        check = check_integer if flags["integer"] else check_number
        low, high = entry.get("low"), entry.get("high")
        for end, value in (("low", low), ("high", high)):
            check(f"{at}.{end}", value, REAL)  # kept as written: 2 stays 2 in the record
        if not low < high:
            raise ConfigError(f"{at}: low = {low!r} must be below high = {high!r}")
        if flags["log"] and low <= 0:
            raise out_of_range(f"{at}.low", low, "(0, high) with log")
        parameters.append(Parameter(name, low, high, **flags))
    return tuple(parameters)


def _targets(value: Any) -> tuple[Target, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(t, dict) for t in value):
        raise ConfigError("targets must be a non-empty array of tables ([[targets]])")
    targets = []
    for i, entry in enumerate(value):
        at = f"targets[{i}]"
        reject_unknown(at, entry, TARGET_KEYS, "key")
        for key in ("scheme", "relative_to"):
            scheme = entry.get(key)
            if key == "relative_to" and scheme is None:
                continue
            check_scheme_name(f"{at}.{key}", scheme)
            if scheme == NOT_A_TARGET:
                raise ConfigError(
                    f"{at}.{key} = {scheme!r}: REVERB is never a calibration target (its "
                    "figures are what the calibrated scenario predicts)"
                )
        if entry.get("relative_to") == entry["scheme"]:
            raise ConfigError(f"{at}.relative_to must name another scheme than {entry['scheme']!r}")
        numbers = {
            key: check_number(f"{at}.{key}", entry.get(key, default), POSITIVE)
            for key, default in (("value", None), ("weight", 1.0))
        }
        target = Target(
            entry["scheme"], entry.get("metric"), **numbers, relative_to=entry.get("relative_to")
        )
        if any(t.label == target.label for t in targets):
            raise ConfigError(f"{at} repeats the target {target.label!r}")
        targets.append(target)
    return tuple(targets)


def _check_configs(spec: CalibrationSpec) -> None:
    """The base config, each parameter's field, the parameters at both ends of their ranges,
    the metrics of the base config's plant, and the controller of every scheme the targets
    need."""
    where = str(spec.path)
    try:
        config = spec.base_config
    except ConfigError as err:
        raise specs.SpecError(f"{where}: base and [set]: {err}") from None
    for p in spec.parameters:
        if p.field in spec.overrides and not p.indices:
            raise specs.SpecError(
                f"{where}: {p.name} is both in [set] and in [parameters]: keep one"
            )
        section, field = p.field.split(".")
        value: Any = config.to_dict().get(section, {}).get(field, None)
        for depth, i in enumerate(p.indices):
            if not isinstance(value, list) or i >= len(value):
                shown = ".".join(p.name.split(".")[: 3 + depth])
                raise specs.SpecError(f"{where}: parameters.{p.name}: {shown} is not an element")
            value = value[i]
    # The two corners, every parameter at its low, then at its high: a pair of parameters on
    # the ends of one noise range is checked together, as the trials will set it.
    names = ", ".join(p.name for p in spec.parameters)
    for end in ("low", "high"):
        try:
            spec.config_at({p.name: getattr(p, end) for p in spec.parameters})
        except ConfigError as err:
            raise specs.SpecError(f"{where}: parameters at their {end} ({names}): {err}") from None
    metrics = summary_metrics(plant_features(config))
    with specs.spec_errors(where):
        for i, target in enumerate(spec.targets):
            check_choice(f"targets[{i}].metric", target.metric, tuple(metrics))
    try:
        policy = spec.controller_bytes()
        for scheme in spec.schemes:
            resolve_controller(spec.source, scheme, config, policy)
    except ValueError as err:
        raise specs.SpecError(f"{where}: controller = {spec.controller!r}: {err}") from None
