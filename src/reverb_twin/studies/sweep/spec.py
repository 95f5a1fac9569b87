"""A sweep's spec (``SPEC.toml``): which scenarios, schemes, seeds and runs; read and checked.

The spec names a base config (layered as everywhere, :func:`reverb_twin.core.loading.load_config`),
overrides for every point (``[set]``), a ``[grid]`` of dotted fields to lists, crossed as a
Cartesian product, and explicit ``[[points]]`` tables appended after the grid. Each point is a
full config: ``load_config(base, {**set, **point overrides})``.

Everything is checked before any work starts, by the one checker of every input
(:mod:`reverb_twin.core.config.checks`), with one-line errors that name the spec file and the
field (:class:`~reverb_twin.studies.specs.SpecError`): unknown keys, values of the wrong type or
out of range, an unknown scheme or controller, a module that cannot be imported, and every
point's config, whose :class:`~reverb_twin.core.config.checks.ConfigError` is prefixed with the
point it comes from.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.agents.resolver import ControllerSource, source_named
from reverb_twin.core.config.checks import (
    COUNT,
    LEGACY_SEED,
    SEED,
    ConfigError,
    check_choice,
    check_distinct,
    check_integer,
    check_integers,
    check_names,
    reject_unknown,
)
from reverb_twin.core.config.schema import Config
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import make_plant
from reverb_twin.core.plants.base import feature_names
from reverb_twin.core.validation import check_scheme_name
from reverb_twin.plugins import import_modules
from reverb_twin.results.sweep_tables import evaluated_seeds
from reverb_twin.simulation.montecarlo import default_shadow
from reverb_twin.studies.specs import (
    SpecError,
    base_files,
    dotted_fields,
    read_spec,
    spec_errors,
)

CONTROLLERS = ("train", "heuristic", "shipped")
"""How each scheme acts (controller sources, :mod:`reverb_twin.agents.resolver`): a PPO policy
trained here, the energy-pumping heuristic, or the policy shipped with the package."""

KEYS = (
    "base",
    "schemes",
    "seeds",
    "runs",
    "eval_seed",
    "controller",
    "imports",
    "set",
    "grid",
    "points",
)
"""The keys a spec may hold."""
MAX_POINTS = 10_000
"""The most points a spec may hold: a typo in a grid (ten lists of ten) should not start
billions of trainings."""
SCHEME_OF_YOUR_OWN = "a scheme of your own: name its module in imports"


@dataclass(frozen=True)
class SweepPoint:
    """One scenario of a sweep: its id, the overrides that define it, and its full config."""

    id: int
    overrides: dict[str, Any]
    config: Config


@dataclass(frozen=True)
class SweepSpec:
    """A parsed and checked spec. ``points`` holds the grid's points, then the explicit ones."""

    path: Path
    base: tuple[Path, ...]
    overrides: dict[str, Any]  # [set]
    grid: dict[str, list[Any]]
    explicit: list[dict[str, Any]]  # [[points]]
    schemes: tuple[str, ...]
    seeds: tuple[int, ...]
    runs: int
    eval_seed: int
    controller: str
    imports: tuple[str, ...]
    points: tuple[SweepPoint, ...]

    @property
    def source(self) -> ControllerSource:
        """Where every scheme's controller comes from."""
        return source_named(self.controller, allowed=CONTROLLERS)

    @property
    def train_seeds(self) -> tuple[int, ...]:
        """The training seeds evaluated: ``seeds`` when training, else (0,) (no training)."""
        return tuple(evaluated_seeds(self.controller, self.seeds))

    @property
    def fields(self) -> list[str]:
        """The swept dotted fields in order: the grid's, then those of the explicit points."""
        names = dict.fromkeys(self.grid)
        for table in self.explicit:
            names |= dict.fromkeys(table)
        return list(names)

    @property
    def features(self) -> tuple[str, ...]:
        """The plant's feature names (every point's plant has the same ones)."""
        return plant_features(self.points[0].config)

    @property
    def shadow(self) -> tuple[str, ...]:
        """The schedulers every run is scored against on its own QIs (the optimality gap,
        ``montecarlo.default_shadow``): those of REVERB when every scheme of the sweep has the
        same ones (``schemes = ["reverb"]``), else none: one table has one set of columns."""
        shadows = {default_shadow(s) for s in self.schemes}
        return shadows.pop() if len(shadows) == 1 else ()

    def field_values(self) -> dict[str, np.ndarray]:
        """Per swept field, its value at each point (index = point id), as the point's config
        resolves it, in one column type: integers, floats, booleans or strings as themselves;
        anything else (a list, a mix of types) as JSON text."""
        configs = [point.config.to_dict() for point in self.points]
        columns = {}
        for name in self.fields:
            section, _, key = name.partition(".")
            columns[name] = _column([config[section][key] for config in configs])
        return columns

    def resolved(self) -> dict[str, Any]:
        """The spec as the manifest records it, base files with their sha256."""
        return {
            "path": str(self.path.resolve()),
            "base": [{"path": str(p.resolve()), "sha256": _sha256(p)} for p in self.base],
            "set": self.overrides,
            "grid": self.grid,
            "points": self.explicit,
            "schemes": list(self.schemes),
            "seeds": list(self.seeds),
            "runs": self.runs,
            "eval_seed": self.eval_seed,
            "controller": self.controller,
            "imports": list(self.imports),
        }


def _column(values: list[Any]) -> np.ndarray:
    kinds = {type(v) for v in values}
    if kinds <= {bool}:
        return np.array(values, dtype=bool)
    if kinds <= {int}:
        return np.array(values, dtype=np.int64)
    if kinds <= {int, float}:
        return np.array(values, dtype=np.float64)
    if kinds <= {str}:
        return np.array(values, dtype=str)
    return np.array([json.dumps(v) for v in values], dtype=str)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# --- reading ------------------------------------------------------------------------------------
def load_spec(path: str | Path) -> SweepSpec:
    """Read, check and expand the spec at ``path``; imports its ``imports`` modules first (so
    that its schemes and plants are known). Raises :class:`SpecError`."""
    path = Path(path)
    where = str(path)
    data = read_spec(path, "sweep spec")
    with spec_errors(where):
        reject_unknown("", data, KEYS, "key")
        imports = check_names("imports", data.get("imports", []))
        try:
            import_modules(imports, option="imports")
        except ValueError as err:
            raise SpecError(f"{where}: {err}") from None
        controller = check_choice("controller", data.get("controller", "train"), CONTROLLERS)
        if "schemes" not in data:
            raise ConfigError('schemes is missing: give a list, e.g. schemes = ["reverb"]')
        schemes = check_names("schemes", data["schemes"], empty=False)
        for i, scheme in enumerate(schemes):
            check_scheme_name(f"schemes[{i}]", scheme, SCHEME_OF_YOUR_OWN)
        grid = dotted_fields("grid", data.get("grid", {}))
        for name, values in grid.items():
            if not isinstance(values, list) or not values:
                raise ConfigError(f"grid.{name} must be a non-empty list of values")
        explicit = data.get("points", [])
        if not isinstance(explicit, list) or not all(isinstance(t, dict) for t in explicit):
            raise ConfigError("points must be an array of tables ([[points]])")
        explicit = [dotted_fields(f"points[{i}]", t) for i, t in enumerate(explicit)]
        overrides = dotted_fields("set", data.get("set", {}))
        for name in grid:
            if name in overrides:
                raise ConfigError(f"{name} is both in [set] and in [grid]: keep one")
        base = base_files(path, data.get("base", []))
        seeds = check_integers("seeds", data.get("seeds", [0]), LEGACY_SEED, empty=False)
        check_distinct("seeds", seeds)
        spec = SweepSpec(
            path=path,
            base=base,
            overrides=overrides,
            grid=grid,
            explicit=explicit,
            schemes=schemes,
            seeds=seeds,
            runs=check_integer("runs", data.get("runs", 1000), COUNT),
            eval_seed=check_integer("eval_seed", data.get("eval_seed", 1000), SEED),
            controller=controller,
            imports=imports,
            points=(),
        )
    return _with_points(spec)


def _with_points(spec: SweepSpec) -> SweepSpec:
    """The spec with its points: the grid's, then the explicit ones, each config loaded and
    checked. A spec with neither has one point: the base config with [set]."""
    where = str(spec.path)
    try:
        load_config(spec.base, spec.overrides)
    except ConfigError as err:
        raise SpecError(f"{where}: base and [set]: {err}") from None
    crossed = math.prod(len(values) for values in spec.grid.values()) if spec.grid else 0
    if crossed + len(spec.explicit) > MAX_POINTS:
        raise SpecError(
            f"{where}: the spec has {crossed + len(spec.explicit)} points: allowed at most "
            f"{MAX_POINTS}"
        )
    product = itertools.product(*spec.grid.values()) if spec.grid else ()
    tables = [dict(zip(spec.grid, values, strict=True)) for values in product]
    origins = [""] * len(tables) + [f"points[{i}]: " for i in range(len(spec.explicit))]
    tables += spec.explicit
    if not tables:
        tables, origins = [{}], [""]
    points = []
    for i, (table, origin) in enumerate(zip(tables, origins, strict=True)):
        try:
            config = load_config(spec.base, {**spec.overrides, **table})
        except ConfigError as err:
            raise SpecError(f"{where}: point {i} ({origin}{override_text(table)}): {err}") from None
        points.append(SweepPoint(i, table, config))
    first = plant_features(points[0].config)
    for point in points[1:]:
        if plant_features(point.config) != first:
            raise SpecError(
                f"{where}: point {point.id} has the features {plant_features(point.config)}, "
                f"point 0 {first}: every point must be of a plant with the same features"
            )
    return replace(spec, points=tuple(points))


def plant_features(config: Config) -> tuple[str, ...]:
    """The feature names of a config's plant."""
    return feature_names(make_plant(config.plant.name, config.plant.process_noise_cov))


def override_text(overrides: Mapping[str, Any]) -> str:
    """A point's overrides as one line: ``a = 1, b = 'x'``."""
    return ", ".join(f"{k} = {v!r}" for k, v in overrides.items()) or "the base config"
