"""Schemes: who is queried each QI, what the DT believes, and whether the agent asks for accuracy.

The paper's five (DESIGN.md, 'Schemes') and ``all`` are registered here. An extension, such as an
energy-aware VoI, is a new scheme beside them: :func:`register_scheme` makes it usable everywhere
a scheme name is, in the twin, the envs, the heuristic, training and the Monte Carlo runner.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from reverb_twin import scheduling
from reverb_twin.scheduling import Scheduler

BeliefKind = Literal["ekf", "oracle", "raw"]
"""``ekf``: the filtered belief; ``oracle``: the true state (Perfect); ``raw``: this QI's
readings alone, with no filter (Traditional)."""


@dataclass(frozen=True)
class Scheme:
    """How one scheme runs."""

    scheduler: Scheduler
    belief: BeliefKind = "ekf"
    requests_accuracy: bool = False  # the agent's action carries eta (REVERB)


SCHEME_REGISTRY: dict[str, Scheme] = {
    "reverb": Scheme(scheduling.voi_schedule, "ekf", requests_accuracy=True),
    "perfect": Scheme(scheduling.perfect_schedule, "oracle"),
    "cost": Scheme(scheduling.cost_schedule, "ekf"),
    "error": Scheme(scheduling.error_schedule, "ekf"),
    "traditional": Scheme(scheduling.traditional_schedule, "raw"),
    "all": Scheme(scheduling.all_schedule, "ekf"),
}


def get_scheme(name: str) -> Scheme:
    """The registered scheme ``name``, with a clear error for an unknown one."""
    if name not in SCHEME_REGISTRY:
        raise ValueError(f"scheme {name!r} is unknown: allowed {', '.join(SCHEME_REGISTRY)}")
    return SCHEME_REGISTRY[name]


def register_scheme(
    name: str, scheduler: Scheduler, belief: BeliefKind = "ekf", requests_accuracy: bool = False
) -> Scheme:
    """Add a scheme. ``scheduler`` has the signature of :func:`scheduling.voi_schedule`."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"scheme name {name!r} must be a plain identifier, e.g. 'energy_voi'")
    if name in SCHEME_REGISTRY:
        raise ValueError(f"scheme {name!r} is already registered")
    if belief not in ("ekf", "oracle", "raw"):
        raise ValueError(f"belief = {belief!r} is unknown: allowed 'ekf', 'oracle', 'raw'")
    if not callable(scheduler):
        raise TypeError(f"scheduler must be callable, got {type(scheduler).__name__}")
    SCHEME_REGISTRY[name] = Scheme(scheduler, belief, requests_accuracy)
    return SCHEME_REGISTRY[name]
