"""The Gymnasium spaces of a :class:`~reverb_twin.core.engine.TwinEngine`: its actions and
observations as float32 boxes. The engine itself knows only their sizes and bounds (the core
needs no Gymnasium); every env, the SB3 adapter and the policy files build their spaces here."""

from __future__ import annotations

import numpy as np
from gymnasium.spaces import Box

from reverb_twin.core.engine import OBSERVATION_BOUND, TwinEngine


def action_space(engine: TwinEngine) -> Box:
    """[action] or, for REVERB, [action, eta_1 .. eta_K], each in [-1, 1]."""
    return Box(-1.0, 1.0, shape=(engine.action_dim,), dtype=np.float32)


def observation_space(engine: TwinEngine) -> Box:
    """The engine's observation (:attr:`~reverb_twin.core.engine.TwinEngine.observation_dim`
    features), each within +-:data:`~reverb_twin.core.engine.OBSERVATION_BOUND`."""
    bound = OBSERVATION_BOUND
    return Box(-bound, bound, shape=(engine.observation_dim,), dtype=np.float32)
