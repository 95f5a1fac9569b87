"""Gymnasium environments of the DT-controlled Mountain Car, and their registration.

``gymnasium.make("reverb_twin/MountainCarTwin-v0", scheme="reverb")`` gives the single env with
Gymnasium's 999-step limit. Bad input raises ValueError; a NaN or infinite action, state or
result raises :class:`NonFiniteError` (a ValueError) naming the episode, the QI and the quantity.
"""

import gymnasium as gym

from reverb_twin.envs.engine import TwinEngine
from reverb_twin.envs.mountain_car_twin import MountainCarTwinEnv
from reverb_twin.envs.vector import (
    MountainCarTwinVecEnv,
    MountainCarTwinVectorEnv,
    episode_streams,
)
from reverb_twin.twin import NonFiniteError

ENV_ID = "reverb_twin/MountainCarTwin-v0"

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="reverb_twin.envs.mountain_car_twin:MountainCarTwinEnv",
        max_episode_steps=999,
    )

__all__ = [
    "ENV_ID",
    "MountainCarTwinEnv",
    "MountainCarTwinVecEnv",
    "MountainCarTwinVectorEnv",
    "NonFiniteError",
    "TwinEngine",
    "episode_streams",
]
