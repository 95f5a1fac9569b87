"""Loading a config in layers: a plant's default TOML, scenario and user files, then dotted
overrides; the result is validated (:func:`reverb_twin.core.validation.validate`)."""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from reverb_twin.core.config.checks import ConfigError, check_choice, check_file, show
from reverb_twin.core.config.schema import Config, config_from_dict
from reverb_twin.core.plants import PLANTS
from reverb_twin.core.validation import validate

DEFAULT_PLANT = "mountain_car"


def plant_config_path(plant: str) -> Path:
    """A plant's default config: its ``default_config``, a file name under the package's
    ``configs/`` or, for a user's plant, a path of its own."""
    check_choice("plant.name", plant, sorted(PLANTS))
    name = Path(PLANTS[plant].default_config)
    if name.is_absolute():
        return name
    return Path(str(resources.files("reverb_twin") / "configs")) / name


def read_toml(path: Path, what: str = "config file") -> dict[str, Any]:
    """The TOML table in the file at ``path``: a config file, or a spec (``what`` names it in
    the error: "sweep spec", ...). Raises :class:`ConfigError` naming the file."""
    name = f"{what} {str(check_file(path, what))!r}"
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ConfigError(f"{name} cannot be read: {err.strerror}") from None
    except ValueError as err:  # TOMLDecodeError, not UTF-8, or an integer of over 4300 digits
        raise ConfigError(f"{name} is not valid TOML: {err}") from None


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
    files = [read_toml(Path(p)) for p in paths]
    plant = (overrides or {}).get("plant.name")
    for data in reversed(files):
        section = data.get("plant", {})
        if plant is None and isinstance(section, Mapping) and "name" in section:
            plant = section["name"]
    plant = DEFAULT_PLANT if plant is None else plant
    if not isinstance(plant, str):
        raise ConfigError(f"plant.name must be a string, got {show(plant)}")
    layered = read_toml(plant_config_path(plant))
    for data in files:
        layered = _layer(layered, data)
    config = config_from_dict(layered)
    return validate(config.with_overrides(overrides) if overrides else config)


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
        raise ConfigError(f"{key} = {show(raw)} is not a value: {err}") from None
    # A value with a newline could define more keys ("1\nw = 2"): then it was no TOML value.
    return key, parsed["v"] if len(parsed) == 1 else raw
