"""What the sweep's and the calibration's specs share: their error, reading the file, the base
config files, tables of dotted config fields, the one checker's errors named by the file, and
the memory their runs need.

A spec's values are checked by :mod:`reverb_twin.core.config.checks`, as a config's fields are,
so that a spec says ``runs = 0 is out of range: allowed [1, inf)`` as a config says
``twin.max_sensors (C) = 0 is out of range: allowed [1, inf)``; :func:`spec_errors` puts the
spec file in front.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from reverb_twin.core.config.checks import ConfigError, check_file
from reverb_twin.core.config.schema import Config
from reverb_twin.core.loading import read_toml
from reverb_twin.simulation.montecarlo import check_memory


class SpecError(ConfigError):
    """A spec that cannot run: the message names the spec file and the field."""


def read_spec(path: Path, what: str) -> dict[str, Any]:
    """The TOML table of the spec file at ``path`` (``what``: "sweep spec", ...), or a
    :class:`SpecError` naming it."""
    try:
        return read_toml(path, what)
    except ConfigError as err:
        raise SpecError(str(err)) from None


@contextlib.contextmanager
def spec_errors(where: str) -> Iterator[None]:
    """Within: a :class:`ConfigError` of the checker (naming the field) becomes a
    :class:`SpecError` that names the spec file ``where`` first."""
    try:
        yield
    except SpecError:
        raise
    except ConfigError as err:
        raise SpecError(f"{where}: {err}") from None


def base_files(spec_path: Path, value: Any) -> tuple[Path, ...]:
    """The base config file(s) a spec names, relative to the spec's folder."""
    names = [value] if isinstance(value, str) else value
    if not isinstance(names, list) or not all(isinstance(n, str) and n.strip() for n in names):
        raise ConfigError("base must be a config file name or a list of them")
    paths = tuple(spec_path.parent / n for n in names)
    for i, p in enumerate(paths):
        check_file(p, "config file", "base" if isinstance(value, str) else f"base[{i}]")
    return paths


def dotted_fields(name: str, table: Any) -> dict[str, Any]:
    """A table of dotted fields. TOML reads an unquoted ``channel.path_loss_exponent = 3`` as
    a nested table, so a key without a dot is a section, whose fields it holds."""
    if not isinstance(table, dict):
        raise ConfigError(f"{name} must be a table of 'section.field' keys")
    fields: dict[str, Any] = {}
    for key, value in table.items():
        if "." in key:
            items = [(key, value)]
        elif isinstance(value, dict):
            items = [(f"{key}.{field}", v) for field, v in value.items()]
        else:
            raise ConfigError(f"{name}.{key} must name a field as 'section.field'")
        for field, v in items:
            if field in fields:
                raise ConfigError(f"{name}.{field} is given twice")
            fields[field] = v
    return fields


def check_spec_memory(
    where: str,
    runs: int,
    evaluations: int,
    configs: Iterable[tuple[str, Config]],
    workers: int | None,
    shadow: Sequence[str] = (),
) -> None:
    """Refuse, before any work, a study whose runs cannot be held in memory, by Monte Carlo's
    own estimate (:func:`~reverb_twin.simulation.montecarlo.check_memory`, as ``reproduce``):
    the columns of ``evaluations`` evaluations of ``runs`` runs each are held together (a sweep
    point's schemes x seeds, a trial's schemes), under each of the ``configs`` (what, config),
    whose networks size the engines of ``workers`` workers (None: one per core)."""
    workers = workers or os.cpu_count() or 1
    for what, config in configs:
        try:
            check_memory(runs * evaluations, config, workers=workers, shadow=shadow)
        except ConfigError as err:
            raise SpecError(
                f"{where}: runs = {runs} for the {evaluations} evaluations of {what}: {err}"
            ) from None
