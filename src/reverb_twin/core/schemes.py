"""Schemes: who is queried each QI, what the DT believes, and whether the agent asks for accuracy.

The paper's five (docs/design.md, 'Schemes'), ``all`` and two of ours are registered: ``optimal``
(REVERB with the exact minimum-power schedule in place of Algorithm 1,
:mod:`reverb_twin.core.scheduling.optimal`) and ``energy`` (the paper's alpha-weighted objective,
:mod:`reverb_twin.core.scheduling.energy`), and the ablation of REVERB's learned eta: REVERB with
eta held constant, ``reverb-eta-min`` and ``reverb-eta-max`` (``agent.eta_min`` and
``agent.eta_max``) and ``reverb-eta-<value>`` for any value in that range (:func:`get_scheme`
reads the value from the name). This registry is the one list of scheme names: the
config, policy files, the CLI, training, the runner, the
figures and the report all look a scheme up here. An extension is a new scheme beside them:
:func:`register_scheme` makes it usable everywhere a scheme name is. A user's module registers
its schemes when imported (``reverb-twin --import MODULE``, or the ``reverb_twin.plugins``
entry-point group).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from reverb_twin.core import scheduling
from reverb_twin.core.beliefs import Belief, KalmanBelief, LeastSquaresBelief, OracleBelief
from reverb_twin.core.scheduling import energy, optimal
from reverb_twin.core.scheduling.base import Scheduler

if TYPE_CHECKING:
    from reverb_twin.core.config.schema import Config

Options = Callable[["Config"], Mapping[str, Any]]
"""A scheduler's keyword options read from the config, e.g. the energy scheme's weight."""

PAPER_SCHEMES = ("reverb", "perfect", "cost", "error", "traditional")
"""The five schemes of the paper's Section V, in its order."""

REPRODUCE_SCHEMES = (*PAPER_SCHEMES, "optimal", "energy")
"""What ``reproduce`` runs by default: the paper's five, then the exact minimum-power scheduler
and the energy-weighted one, each with its own policy."""

FIXED_ETA_PREFIX = "reverb-eta-"
"""``reverb-eta-<value>`` names REVERB with eta held at ``value`` (e.g. ``reverb-eta-1e3``)."""

FIXED_ETA_BOUNDS = {"min": "eta_min", "max": "eta_max"}
"""The names' words for the ends of the agent's range, and the ``agent`` fields they stand for."""

ABLATION_SCHEMES = tuple(FIXED_ETA_PREFIX + word for word in FIXED_ETA_BOUNDS)
"""REVERB with eta fixed at ``agent.eta_min`` and at ``agent.eta_max``: what the learned eta is
compared against (:mod:`reverb_twin.reporting.ablation`)."""

ABLATION_SWEEP = (
    ABLATION_SCHEMES[0],
    *(f"{FIXED_ETA_PREFIX}1e{k}" for k in (3, 4, 5)),
    ABLATION_SCHEMES[1],
)
"""What ``reproduce`` runs beside REVERB where policies are shipped for them: eta fixed at
eta_min, at one constant per decade from 1e3 to 1e5, and at eta_max. Below 1 / xi^2 = 100 a
fixed eta asks no more than the DT does, so the sweep starts a decade above it."""


@dataclass(frozen=True)
class Scheme:
    """How one scheme runs, and how tables name it (its figure colour is a reporting matter:
    :mod:`reverb_twin.reporting.colors`)."""

    scheduler: Scheduler
    belief: type[Belief] = KalmanBelief
    requests_accuracy: bool = False  # the agent's action carries eta (REVERB)
    display_name: str = ""
    options: Options | None = None  # the scheduler's keyword options from the config
    chooses_by_power: bool = False  # its scheduler weighs the SAs' powers: the channel matters
    # REVERB's ablation: eta held at this constant instead of learned, a value or the name of an
    # agent bound ("eta_min", "eta_max"); the agent outputs the plant action alone
    fixed_eta: float | str | None = None

    def fixed_eta_value(self, eta_min: float, eta_max: float) -> float | None:
        """The constant eta of a fixed-eta scheme, given the agent's range [eta_min, eta_max]
        (None for any other scheme); :func:`reverb_twin.core.validation.fixed_eta` checks it."""
        if self.fixed_eta is None:
            return None
        if isinstance(self.fixed_eta, str):
            return {"eta_min": eta_min, "eta_max": eta_max}[self.fixed_eta]
        return float(self.fixed_eta)

    def scheduler_for(self, config: Config) -> Scheduler:
        """The scheduler with its options from ``config`` bound (the twin calls this)."""
        if self.options is None:
            return self.scheduler
        return functools.partial(self.scheduler, **self.options(config))


def energy_options(config: Config) -> dict[str, float]:
    """The energy scheme's alpha: ``twin.energy_weight``."""
    return {"weight": config.twin.energy_weight}


SCHEME_REGISTRY: dict[str, Scheme] = {
    "reverb": Scheme(scheduling.voi_schedule, KalmanBelief, True, display_name="REVERB"),
    "perfect": Scheme(scheduling.perfect_schedule, OracleBelief, display_name="Perfect"),
    "cost": Scheme(scheduling.cost_schedule, KalmanBelief, display_name="Cost-based"),
    "error": Scheme(scheduling.error_schedule, KalmanBelief, display_name="Error-based"),
    "traditional": Scheme(
        scheduling.traditional_schedule, LeastSquaresBelief, display_name="Traditional"
    ),
    "all": Scheme(scheduling.all_schedule, KalmanBelief, display_name="All SAs"),
    "optimal": Scheme(
        optimal.optimal_schedule, KalmanBelief, True, display_name="Optimal", chooses_by_power=True
    ),
    "energy": Scheme(
        energy.energy_schedule,
        KalmanBelief,
        True,
        display_name="Energy-weighted",
        options=energy_options,
        chooses_by_power=True,
    ),
}


def fixed_eta_scheme(eta: float | str, display: str) -> Scheme:
    """REVERB's scheduler and EKF belief with eta held at ``eta`` (a value, or "eta_min" /
    "eta_max"): the policy gives the plant action only; the reward still charges
    kappa * mean_k eta (eq. reward_shaping), so the constant pays its own cost."""
    return Scheme(scheduling.voi_schedule, KalmanBelief, display_name=display, fixed_eta=eta)


for _word, _bound in FIXED_ETA_BOUNDS.items():
    SCHEME_REGISTRY[FIXED_ETA_PREFIX + _word] = fixed_eta_scheme(_bound, f"REVERB, eta = {_bound}")


def is_fixed_eta_name(name: object) -> bool:
    """Whether ``name`` is of the form ``reverb-eta-<value>`` (well formed or not)."""
    return isinstance(name, str) and name.startswith(FIXED_ETA_PREFIX)


@functools.cache
def _fixed_eta_by_value(name: str) -> Scheme:
    """``reverb-eta-<value>``, read from its name; a ValueError for a value that is no number."""
    text = name[len(FIXED_ETA_PREFIX) :]
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.0 < value < float("inf"):
        raise ValueError(
            f"scheme {name!r}: eta {text!r} is not a positive number: allowed "
            f"{FIXED_ETA_PREFIX}<value> with value in [agent.eta_min, agent.eta_max] "
            f"(e.g. {FIXED_ETA_PREFIX}1e3), or {', '.join(ABLATION_SCHEMES)}"
        )
    return fixed_eta_scheme(value, f"REVERB, eta = {text}")


_REGISTERED_COLORS: dict[str, str] = {}
"""Colours given through ``register_scheme(color=...)``, which is deprecated (it goes in 0.4):
the figures read them after their own table (:func:`reverb_twin.reporting.colors.scheme_color`)."""


def get_scheme(name: str) -> Scheme:
    """The registered scheme ``name``, or REVERB with eta fixed at the value a
    ``reverb-eta-<value>`` name gives, with a clear error for an unknown one. Whether that value
    lies in the agent's range needs the config: :func:`reverb_twin.core.validation.fixed_eta`."""
    if name in SCHEME_REGISTRY:
        return SCHEME_REGISTRY[name]
    if is_fixed_eta_name(name):
        return _fixed_eta_by_value(name)
    allowed = ", ".join([*SCHEME_REGISTRY, f"{FIXED_ETA_PREFIX}<value>"])
    raise ValueError(f"scheme {name!r} is unknown: allowed {allowed}")


def is_scheme(name: object) -> bool:
    """Whether ``name`` names a scheme: a registered one or a well-formed
    ``reverb-eta-<value>`` (whose value the config may still refuse)."""
    try:
        get_scheme(name)  # type: ignore[arg-type]
    except (ValueError, TypeError):
        return False
    return True


def scheme_names() -> tuple[str, ...]:
    """Every registered scheme, the paper's first."""
    return tuple(SCHEME_REGISTRY)


def display_name(name: str) -> str:
    """How a scheme is named in tables and figures (its registered name if it gave none)."""
    scheme = get_scheme(name) if is_scheme(name) else None
    return scheme.display_name if scheme and scheme.display_name else name


def registered_color(name: str) -> str | None:
    """The colour scheme ``name`` was registered with through the deprecated ``color`` keyword
    of :func:`register_scheme`, if any."""
    return _REGISTERED_COLORS.get(name)


BELIEFS: tuple[type[Belief], ...] = (KalmanBelief, OracleBelief, LeastSquaresBelief)


def register_scheme(
    name: str,
    scheduler: Scheduler,
    belief: type[Belief] = KalmanBelief,
    requests_accuracy: bool = False,
    display_name: str = "",
    color: str | None = None,
    options: Options | None = None,
    chooses_by_power: bool = False,
) -> Scheme:
    """Add a scheme. ``scheduler`` has the signature of :func:`scheduling.voi_schedule`;
    ``belief`` is one of :data:`BELIEFS` (or a class of your own with their interface);
    ``options(config)`` gives keyword arguments for the scheduler read from the config;
    ``chooses_by_power`` says the scheduler weighs the SAs' powers (``network.power_w``), so a
    sweep trains its policy anew for every channel. ``color`` is deprecated (a
    DeprecationWarning; it goes in 0.4): the figures' colours are set with
    :func:`reverb_twin.reporting.colors.set_scheme_color`."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"scheme name {name!r} must be a plain identifier, e.g. 'energy_voi'")
    if name in SCHEME_REGISTRY:
        raise ValueError(f"scheme {name!r} is already registered")
    if not (isinstance(belief, type) and hasattr(belief, "update") and hasattr(belief, "check")):
        names = ", ".join(b.__name__ for b in BELIEFS)
        raise ValueError(f"belief = {belief!r} is not a belief class: allowed {names}, or yours")
    if not callable(scheduler):
        raise TypeError(f"scheduler must be callable, got {type(scheduler).__name__}")
    if options is not None and not callable(options):
        raise TypeError(f"options must be callable, got {type(options).__name__}")
    if color is not None:
        warnings.warn(
            "register_scheme(color=...) is deprecated and goes in 0.4: colours belong to the "
            f"figures; call reverb_twin.reporting.colors.set_scheme_color({name!r}, {color!r})",
            DeprecationWarning,
            stacklevel=2,
        )
        _REGISTERED_COLORS[name] = color
    SCHEME_REGISTRY[name] = Scheme(
        scheduler, belief, requests_accuracy, display_name, options, chooses_by_power
    )
    return SCHEME_REGISTRY[name]
