"""The plant protocol: what the twin, the envs and the studies need to know about a process.

The paper writes the process as s_t = f(s_{t-1}) + B a_{t-1} + u_t, u_t ~ N(0, C_u)
(eq. dynamic_model). A plant supplies the deterministic part and its Jacobian for the EKF, its
features (names, units, which are angles), its action bounds, its state bounds, its success rule
and its reward, and a default config; the process noise is added by :func:`noisy_step`.

Nothing above the plant holds a plant's numbers: the envs scale actions from the action bounds,
the metrics are named after the features, the figures take their labels and units from here.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from reverb_twin.core.random_streams import RandomSource, psd_factor, standard_normal
from reverb_twin.core.row_products import row_matmul


@dataclass(frozen=True)
class Feature:
    """One state feature s_k: its name, its unit, and whether it is an angle.

    An angle's differences wrap to [-pi, pi) (:func:`wrap_residual`): the EKF's innovation and
    the estimation error of an angle are never larger than half a turn.
    """

    name: str
    unit: str
    periodic: bool = False


ParameterValues = Mapping[str, float | np.ndarray] | None
"""Values of a plant's physical parameters by name: a float each, or a (B,) array that gives
every episode of a batch its own value (a world that draws its parameters per episode)."""


@runtime_checkable
class Plant(Protocol):
    """A batched, deterministic plant model. Arrays carry a leading batch axis B.

    Actions are (B, A) in the plant's own units, within ``action_low`` .. ``action_high``.
    """

    name: ClassVar[str]
    """The registry key (``plant.name`` in a config)."""
    features: ClassVar[tuple[Feature, ...]]
    action_low: ClassVar[tuple[float, ...]]
    action_high: ClassVar[tuple[float, ...]]
    max_episode_steps: ClassVar[int]
    """The default episode length (``plant.max_episode_steps`` overrides it)."""
    terminates_at_goal: ClassVar[bool]
    """True: an episode ends when :meth:`at_goal` holds (Mountain Car). False: it runs to the step
    limit and success is the share of its last ``success_window`` QIs at the goal (Pendulum)."""
    success_window: ClassVar[int]
    default_config: ClassVar[str]
    """File name of the plant's default TOML under ``reverb_twin/configs``."""
    process_noise_cov: np.ndarray
    """C_u (K, K), the covariance of the additive process noise u_t."""
    nominal: ClassVar[dict[str, float]]
    """The physical parameters f depends on, by name, at their nominal values. Each is also an
    attribute of the instance: the nominal value, or what ``parameters`` gave. Optional, with
    ``parameter_limits``: a plant without them has no parameters to draw or track
    (:func:`nominal_parameters`)."""
    parameter_limits: ClassVar[dict[str, tuple[float, float]]]
    """[low, high] that each parameter may take, so that the plant stays physical."""

    def step(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """f(s) + B a: next state (B, K) from state (B, K) and action (B, A)."""
        ...

    def jacobian(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """d step / d state, shape (B, K, K): the matrix P of eq. prior_error."""
        ...

    def parameter_jacobian(
        self, state: np.ndarray, action: np.ndarray, names: tuple[str, ...]
    ) -> np.ndarray:
        """d step / d theta, shape (B, K, P), for the physical parameters ``names`` (P of
        :attr:`nominal`'s): what parameter tracking (:mod:`reverb_twin.core.tracking`) needs."""
        ...

    def clip(self, state: np.ndarray) -> np.ndarray:
        """Project a state onto the plant's bounds (and wrap its angles)."""
        ...

    def at_goal(self, state: np.ndarray) -> np.ndarray:
        """Boolean (B,): whether each state meets the plant's success rule."""
        ...

    def initial_state(self, n: int, rng: RandomSource) -> np.ndarray:
        """Draw n initial states (n, K)."""
        ...

    def reward(self, state: np.ndarray, action: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """The plant's own per-step reward r_t (B,) for ``action`` taken in ``previous`` that led
        to ``state`` (Mountain Car rewards the arrival, Pendulum the state it acted in)."""
        ...

    @property
    def low(self) -> np.ndarray:
        """Lower state bounds (K,)."""
        ...

    @property
    def high(self) -> np.ndarray:
        """Upper state bounds (K,)."""
        ...


def state_dim(plant: Plant | type) -> int:
    """K, the number of state features."""
    return len(plant.features)


def action_dim(plant: Plant | type) -> int:
    """A, the number of action components."""
    return len(plant.action_low)


def feature_names(plant: Plant | type) -> tuple[str, ...]:
    """The names of a plant's K features, in state order."""
    return tuple(f.name for f in plant.features)


def periodic(plant: Plant | type) -> np.ndarray:
    """Boolean (K,): which features are angles."""
    return np.array([f.periodic for f in plant.features], dtype=bool)


def nominal_parameters(plant: Plant | type) -> dict[str, float]:
    """The plant's physical parameters at their nominal values; {} for a plant that names none
    (a plant written before model mismatch existed)."""
    return dict(getattr(plant, "nominal", {}))


def physical(plant: Plant, parameters: ParameterValues) -> list[float | np.ndarray]:
    """The values of ``plant.nominal``'s parameters, in its order: those of ``parameters``, the
    plant's own for the rest (nominal ones while it is being built). A ValueError names an
    unknown parameter or a value out of its limits."""
    given = dict(parameters or {})
    known = nominal_parameters(plant)
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise ValueError(f"{plant.name} has no parameter {unknown[0]!r}: allowed {sorted(known)}")
    values = []
    for name, nominal in known.items():
        value = given.get(name, getattr(plant, name, nominal))
        low, high = plant.parameter_limits[name]
        array = np.asarray(value, dtype=np.float64)
        if not (np.isfinite(array).all() and (array >= low).all() and (array <= high).all()):
            raise ValueError(f"{plant.name} parameter {name} must be in [{low}, {high}]")
        values.append(value if array.ndim == 0 else array)
    return values


def with_parameters(plant: Plant, parameters: ParameterValues) -> Plant:
    """A copy of ``plant`` with ``parameters`` in place of its own: with (B,) arrays, one model
    per episode of a batch, in one object."""
    model = copy.copy(plant)
    for name, value in zip(nominal_parameters(plant), physical(plant, parameters), strict=True):
        setattr(model, name, value)
    return model


def process_noise(given: np.ndarray | None, default: np.ndarray) -> np.ndarray:
    """C_u: ``given`` if any (checked against the default's shape), else ``default``."""
    cov = default if given is None else np.asarray(given, dtype=float)
    if cov.shape != default.shape:
        raise ValueError(f"process_noise_cov must have shape {default.shape}, got {cov.shape}")
    return cov


def scalar_action(action: np.ndarray, batch: int) -> np.ndarray:
    """The one component, (B,), of an action of shape (B, 1) or (B,)."""
    return np.asarray(action, dtype=np.float64).reshape(batch, -1)[:, 0]


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """An angle mapped onto [-pi, pi)."""
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def wrap_residual(difference: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """A difference of states (..., K) with its angle features (``angles``, (K,)) wrapped."""
    if not angles.any():
        return difference
    return np.where(angles, wrap_angle(difference), difference)


def noisy_step(
    plant: Plant, state: np.ndarray, action: np.ndarray, rng: RandomSource
) -> np.ndarray:
    """The physical world: s_t = clip(f(s_{t-1}) + B a_{t-1} + u_t), u_t ~ N(0, C_u).

    The clip keeps the noisy state inside the plant's bounds, as the real process would.
    """
    mean = plant.step(state, action)
    noise = row_matmul(
        standard_normal(rng, len(mean), mean.shape[1:]), psd_factor(plant.process_noise_cov).T
    )
    return plant.clip(mean + noise)
