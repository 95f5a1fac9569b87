"""Which config an env runs: the caller's, or the default config of the plant it names.

Every env (single, native vector, SB3 adapter) and the Gymnasium registration resolve their
config here, so that ``TwinEnv(plant="pendulum")`` and ``gymnasium.make("reverb_twin/
PendulumTwin-v0")`` run the same experiment. Light: TOML and numpy only, no torch, no SB3.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.config.schema import Config
from reverb_twin.core.loading import load_config
from reverb_twin.core.validation import validate


def default_config(plant: str | None = None) -> Config:
    """The plant's default config; the paper's set-up (Mountain Car) when no plant is named."""
    return load_config() if plant is None else load_config(overrides={"plant.name": plant})


def resolve_config(
    plant: str | None = None,
    config: Config | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Config:
    """``config`` (or ``plant``'s default config) with ``overrides`` applied.

    A ``config`` of another plant than the one named is a ConfigError: the env would otherwise
    silently run a plant the caller did not ask for.
    """
    if config is None:
        config = default_config(plant)
    elif plant is not None and config.plant.name != plant:
        raise ConfigError(
            f"plant={plant!r} but the config's plant.name is {config.plant.name!r}; "
            "pass one of them, or a config of that plant"
        )
    return validate(config.with_overrides(overrides)) if overrides else config
