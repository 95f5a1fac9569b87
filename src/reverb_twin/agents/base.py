"""What every controller offers: a batched, deterministic ``act`` on env observations."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Controller(Protocol):
    """Maps a batch of observations (N, obs_dim) to a batch of actions (N, action_dim)."""

    scheme: str

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Deterministic actions for a batch of observations."""
        ...
