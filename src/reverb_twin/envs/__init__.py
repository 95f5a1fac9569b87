"""Gymnasium environments of a DT-controlled plant, and their registration.

- :class:`TwinEnv`: one episode, a Gymnasium ``Env`` (``render_mode="rgb_array"`` draws it);
- :class:`TwinVectorEnv`: N episodes as one batch, a native Gymnasium ``VectorEnv``;
- :class:`TwinVecEnv`: the same batch as a Stable-Baselines3 ``VecEnv``, for training.

Importing this package registers one Gymnasium ID per plant (:mod:`.registration`), so
``gymnasium.make("reverb_twin.envs:reverb_twin/MountainCarTwin-v0", scheme="reverb")`` works in
a fresh interpreter. Importing it is light: the env classes load on first use, and only
``TwinVecEnv`` imports Stable-Baselines3 (and so torch).

Bad input raises ValueError; a NaN or infinite action, state or result raises
:class:`NonFiniteError` (a ValueError) naming the episode, the QI and the quantity.

``MountainCarTwinEnv``, ``MountainCarTwinVectorEnv`` and ``MountainCarTwinVecEnv`` are
deprecated aliases of the three classes (a DeprecationWarning); they go in 0.3.
"""

from __future__ import annotations

import importlib
import warnings
from typing import TYPE_CHECKING, Any

from reverb_twin.envs.registration import ENV_ID, env_id, register_envs

if TYPE_CHECKING:
    from reverb_twin.core.engine import TwinEngine
    from reverb_twin.core.twin import NonFiniteError
    from reverb_twin.envs.sb3 import TwinVecEnv
    from reverb_twin.envs.twin_env import TwinEnv
    from reverb_twin.envs.vector import TwinVectorEnv, episode_streams

register_envs()

_LAZY = {
    "NonFiniteError": "reverb_twin.core.twin",
    "TwinEngine": "reverb_twin.core.engine",
    "TwinEnv": "reverb_twin.envs.twin_env",
    "TwinVecEnv": "reverb_twin.envs.sb3",
    "TwinVectorEnv": "reverb_twin.envs.vector",
    "episode_streams": "reverb_twin.envs.vector",
}
_DEPRECATED = {
    "MountainCarTwinEnv": "TwinEnv",
    "MountainCarTwinVecEnv": "TwinVecEnv",
    "MountainCarTwinVectorEnv": "TwinVectorEnv",
}


def __getattr__(name: str) -> Any:
    """Load an env class on first use; warn for a deprecated name (PEP 562)."""
    if name in _DEPRECATED:
        new = _DEPRECATED[name]
        warnings.warn(
            f"reverb_twin.envs.{name} is deprecated and will be removed in 0.3: use {new}, "
            "which works for any plant",
            DeprecationWarning,
            stacklevel=2,
        )
        return __getattr__(new)
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | set(_DEPRECATED))


__all__ = [
    "ENV_ID",
    "NonFiniteError",
    "TwinEngine",
    "TwinEnv",
    "TwinVecEnv",
    "TwinVectorEnv",
    "env_id",
    "episode_streams",
    "register_envs",
]
