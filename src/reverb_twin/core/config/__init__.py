"""The configuration schema (:mod:`.schema`: one frozen dataclass per section) and the one
range/type checker that every input goes through (:mod:`reverb_twin.core.config.checks`).

Loading files and the checks across domains are one layer up, in :mod:`reverb_twin.core.loading`
and :mod:`reverb_twin.core.validation`.
"""

from reverb_twin.core.config.checks import ConfigError, Range
from reverb_twin.core.config.schema import (
    AgentConfig,
    ChannelConfig,
    Config,
    NetworkConfig,
    PlantConfig,
    PPOConfig,
    SensorSpec,
    TwinConfig,
    config_from_dict,
)

__all__ = [
    "AgentConfig",
    "ChannelConfig",
    "Config",
    "ConfigError",
    "NetworkConfig",
    "PPOConfig",
    "PlantConfig",
    "Range",
    "SensorSpec",
    "TwinConfig",
    "config_from_dict",
]
