"""Gymnasium IDs of the twin envs: one per registered plant, ``reverb_twin/<Plant>Twin-v0``.

``import reverb_twin.envs`` registers them (Gymnasium 1.x loads no plugins by itself), so

    gymnasium.make("reverb_twin.envs:reverb_twin/MountainCarTwin-v0", scheme="reverb")

works in a fresh interpreter: Gymnasium imports the module before the ``:`` first. The ID of
plant ``mountain_car`` is ``reverb_twin/MountainCarTwin-v0``, of ``pendulum``
``reverb_twin/PendulumTwin-v0``. Its env gets ``plant=<name>`` and so runs that plant's default
config. The step limit is the config's ``plant.max_episode_steps``: the env truncates by itself,
so no TimeLimit is registered, and ``overrides={"plant.max_episode_steps": 2000}`` is honoured.
``make_vec(..., vectorization_mode="vector_entry_point")`` gives the native ``TwinVectorEnv``.

Light on purpose: registering imports Gymnasium's registry, the plant registry and the config
loader, not the envs (no torch, no Stable-Baselines3).
"""

from __future__ import annotations

import gymnasium as gym

from reverb_twin.core.plants import PLANTS
from reverb_twin.envs.defaults import default_config

NAMESPACE = "reverb_twin"

unavailable: dict[str, str] = {}
"""Plants left unregistered because their default config does not load, with the reason."""


def env_id(plant: str) -> str:
    """``reverb_twin/<CamelCase plant name>Twin-v0``, e.g. ``reverb_twin/MountainCarTwin-v0``."""
    camel = "".join(part.capitalize() for part in plant.split("_"))
    return f"{NAMESPACE}/{camel}Twin-v0"


ENV_ID = env_id("mountain_car")
"""The paper's env: the DT-controlled Mountain Car."""


def register_envs() -> tuple[str, ...]:
    """Register one ID per plant in :data:`reverb_twin.core.plants.PLANTS`; return the IDs
    registered.

    Idempotent: call it again after adding a plant. A plant whose default config cannot be loaded
    yet is skipped without error (its reason is kept in :data:`unavailable`), so one unfinished
    plant does not break ``import reverb_twin.envs`` for the others.
    """
    ids = []
    for plant in PLANTS:
        try:
            default_config(plant)
        except Exception as err:  # any failure of that plant's TOML or of its plant class
            unavailable[plant] = f"{type(err).__name__}: {err}"
            continue
        unavailable.pop(plant, None)
        ids.append(env_id(plant))
        if ids[-1] not in gym.registry:
            gym.register(
                id=ids[-1],
                entry_point="reverb_twin.envs.twin_env:TwinEnv",
                vector_entry_point="reverb_twin.envs.vector:TwinVectorEnv",
                max_episode_steps=None,  # the env truncates at config.plant.max_episode_steps
                kwargs={"plant": plant},
            )
    return tuple(ids)
