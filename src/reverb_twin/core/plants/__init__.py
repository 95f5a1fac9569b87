"""Plant models. Register a new plant in :data:`PLANTS` to use it by name in a config."""

from reverb_twin.core.plants.base import ParameterValues, Plant, noisy_step, with_parameters
from reverb_twin.core.plants.mountain_car import MountainCar
from reverb_twin.core.plants.pendulum import Pendulum
from reverb_twin.plugins import user_code

PLANTS: dict[str, type] = {"mountain_car": MountainCar, "pendulum": Pendulum}


def make_plant(name: str, process_noise_cov=None, parameters: ParameterValues = None) -> Plant:
    """Instantiate a registered plant by name, with process noise C_u and, if given, physical
    parameters other than its nominal ones."""
    if name not in PLANTS:
        raise ValueError(f"plant {name!r} is unknown: allowed {sorted(PLANTS)}")
    # A user's plant (a plugin's) may raise anything: one line naming it; a ValueError is
    # already a refusal in one line.
    with user_code(f"plant {name!r}: creating it", passes=(ValueError,)):
        if parameters:
            return PLANTS[name](process_noise_cov, parameters)
        return PLANTS[name](process_noise_cov)


__all__ = [
    "PLANTS",
    "MountainCar",
    "Pendulum",
    "Plant",
    "make_plant",
    "noisy_step",
    "with_parameters",
]
