"""Cross-domain checks of a whole config: what no section can check alone (Lemma 1 power at the
network's distances, scheme names against the registry)."""

from __future__ import annotations

import dataclasses

import numpy as np

from reverb_twin.core.config.checks import ConfigError, show
from reverb_twin.core.config.schema import ChannelConfig, Config, NetworkConfig, PPOConfig
from reverb_twin.core.radio.channel import required_power
from reverb_twin.core.schemes import SCHEME_REGISTRY


def validate(config: Config) -> Config:
    """``config``, once the checks that span domains pass: the schemes that ``ppo`` names are
    registered, and Lemma 1 gives a finite, positive power at the network's distances.

    :func:`reverb_twin.core.loading.load_config` and the twin call it; a config built by hand
    from the dataclasses is checked section by section only, until then.
    :raises ConfigError: naming the field and what is allowed.
    """
    check_scheme_names(config.ppo)
    check_power(config.channel, config.network)
    return config


def check_scheme_names(ppo: PPOConfig) -> None:
    """Refuse a scheme name in ``ppo.scheme_timesteps`` or ``ppo.select_schemes`` that no
    registered scheme carries (a plugin's schemes count once its module is imported)."""
    for scheme in ppo.scheme_timesteps:
        if scheme not in SCHEME_REGISTRY:
            raise ConfigError(
                f"ppo.scheme_timesteps.{scheme} names an unknown scheme: allowed "
                f"{', '.join(SCHEME_REGISTRY)}"
            )
    for i, scheme in enumerate(ppo.select_schemes):
        if not isinstance(scheme, str) or scheme not in SCHEME_REGISTRY:
            raise ConfigError(
                f"ppo.select_schemes[{i}] = {show(scheme)} names no registered scheme: "
                f"allowed {', '.join(SCHEME_REGISTRY)}"
            )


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
