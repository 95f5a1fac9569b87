"""Controllers of the DT: PPO through Stable-Baselines3 (training), the heuristic, the policy
files and the shipped policies (acting in numpy, :mod:`reverb_twin.agents.numpy_actor`), and the
resolver that builds any of them from its source (:mod:`reverb_twin.agents.resolver`)."""

from reverb_twin.agents.heuristic import EnergyPumpingController
from reverb_twin.agents.policy_file import (
    PolicyError,
    TrainedPolicy,
    load_policy,
    shipped_policy_path,
    shipped_seeds,
)
from reverb_twin.agents.resolver import ControllerSource, resolve_controller

__all__ = [
    "ControllerSource",
    "EnergyPumpingController",
    "PolicyError",
    "TrainedPolicy",
    "TrainingDivergedError",
    "load_policy",
    "resolve_controller",
    "shipped_policy_path",
    "shipped_seeds",
]


def __getattr__(name: str) -> type:
    """``TrainingDivergedError`` on first use: it lives with PPO, which imports torch."""
    if name == "TrainingDivergedError":
        from reverb_twin.agents.ppo import TrainingDivergedError

        return TrainingDivergedError
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
