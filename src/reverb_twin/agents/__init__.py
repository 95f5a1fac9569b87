"""Controllers of the DT: PPO through Stable-Baselines3, the heuristic, and the shipped policies."""

from reverb_twin.agents.heuristic import EnergyPumpingController
from reverb_twin.agents.policy_file import (
    PolicyError,
    TrainedPolicy,
    load_policy,
    shipped_policy_path,
)

__all__ = [
    "EnergyPumpingController",
    "PolicyError",
    "TrainedPolicy",
    "load_policy",
    "shipped_policy_path",
]
