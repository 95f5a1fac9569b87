"""Cross-domain checks of a whole config: what no section can check alone, for it needs a model
or a registry (the plant's state bounds, Lemma 1 power at the network's distances, scheme names
against the registry, a fixed-eta scheme's eta against the agent's range), and the one check of
a scheme name that the CLI and the specs use too."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from reverb_twin.core.config.checks import (
    ConfigError,
    Range,
    check_choice,
    check_number,
    reject_unknown,
)
from reverb_twin.core.config.schema import (
    AgentConfig,
    ChannelConfig,
    Config,
    NetworkConfig,
    PlantConfig,
    PPOConfig,
    TwinConfig,
)
from reverb_twin.core.plants import make_plant
from reverb_twin.core.radio.channel import required_power
from reverb_twin.core.schemes import (
    FIXED_ETA_PREFIX,
    SCHEME_REGISTRY,
    get_scheme,
    is_fixed_eta_name,
)


def validate(config: Config) -> Config:
    """``config``, once the checks that span domains pass: the schemes that ``ppo`` names are
    registered, the initial belief's mean lies within the plant's state bounds, and Lemma 1
    gives a finite, positive power at the network's distances.

    :func:`reverb_twin.core.loading.load_config` and the twin call it; a config built by hand
    from the dataclasses is checked section by section only, until then. The power limit
    ``channel.max_power_w`` is the twin's to check (:class:`~reverb_twin.core.twin.DigitalTwin`):
    whether it leaves enough SAs depends on the network drawn or given, and on the scheme's
    belief.
    :raises ConfigError: naming the field and what is allowed.
    """
    check_scheme_names(config.ppo, config.agent)
    check_initial_mean(config.plant, config.twin)
    check_power(config.channel, config.network)
    return config


def check_scheme_name(name: str, value: Any, why: str = "") -> str:
    """``value``, the name of a registered scheme (a plugin's schemes count once its module is
    imported) or a well-formed ``reverb-eta-<value>``, else an error naming the field ``name``;
    ``why`` says how a scheme of one's own is registered from where the name was given. The
    fixed eta's range is the config's to check (:func:`fixed_eta`)."""
    if is_fixed_eta_name(value):
        try:
            get_scheme(value)
        except ValueError as err:
            raise ConfigError(f"{name}: {err}") from None
        return value
    return check_choice(name, value, (*SCHEME_REGISTRY, f"{FIXED_ETA_PREFIX}<value>"), why)


def fixed_eta(scheme: str, agent: AgentConfig, where: str = "scheme") -> float | None:
    """The constant eta of a fixed-eta scheme (None for any other), refused with an error
    naming ``where`` unless it lies in the agent's range [agent.eta_min, agent.eta_max]."""
    eta = get_scheme(scheme).fixed_eta_value(agent.eta_min, agent.eta_max)
    if eta is not None and not agent.eta_min <= eta <= agent.eta_max:
        raise ConfigError(
            f"{where} {scheme!r} holds eta at {eta:g}, out of range: allowed "
            f"[agent.eta_min, agent.eta_max] = [{agent.eta_min:g}, {agent.eta_max:g}]"
        )
    return eta


def check_scheme_names(ppo: PPOConfig, agent: AgentConfig) -> None:
    """Refuse a scheme name in ``ppo.scheme_timesteps`` or ``ppo.select_schemes`` that no
    scheme carries, or a fixed eta outside the agent's range."""
    fixed = [s for s in ppo.scheme_timesteps if is_fixed_eta_name(s)]
    others = {s: n for s, n in ppo.scheme_timesteps.items() if s not in fixed}
    reject_unknown("ppo.scheme_timesteps", others, tuple(SCHEME_REGISTRY), "scheme")
    named = [(f"ppo.scheme_timesteps.{s}", s) for s in fixed]
    named += [(f"ppo.select_schemes[{i}]", s) for i, s in enumerate(ppo.select_schemes)]
    for where, scheme in named:
        fixed_eta(check_scheme_name(where, scheme), agent, where)


def check_initial_mean(plant: PlantConfig, twin: TwinConfig) -> None:
    """Refuse an initial belief whose mean lies outside the plant's state bounds."""
    model = make_plant(plant.name)
    for i, (mean, low, high) in enumerate(
        zip(twin.initial_mean, model.low, model.high, strict=True)
    ):
        bounds = Range(float(low), float(high), reason=f"the state bounds of {plant.name}")
        check_number(f"twin.initial_mean[{i}]", mean, bounds)


def check_power(channel: ChannelConfig, network: NetworkConfig) -> None:
    """Refuse a channel and network for which Lemma 1 gives no finite, positive power.

    The power grows with distance, so it is computed at the network's nearest and farthest SA.
    Each field has its own range; this catches their combinations (a high noise floor, a low
    system gain and a far SA may overflow together) and Azari's formula outside its validity.
    """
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
