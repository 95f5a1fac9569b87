"""
A plant of your own: three rooms, the twin and Algorithm 1
==========================================================

Mountain Car and Pendulum are two plants of :data:`reverb_twin.core.plants.PLANTS`; a plant of
your own is a class with the :class:`reverb_twin.core.plants.Plant` protocol, registered there.
Here, K = 3: the temperatures of three rooms in a row, a heater in the first, and the task of
warming the third. Everything above the plant (the twin, Algorithm 1, the envs, the metrics,
the figures) takes its features, units and bounds from it.
"""

# %%
# The plant
# ---------
# With T_k the temperature of room k above the outside [degC], each QI (one minute),
#
#     T_1' = T_1 + a (T_2 - T_1) - loss T_1 + b u,
#     T_2' = T_2 + a (T_1 - T_2) + a (T_3 - T_2) - loss T_2,
#     T_3' = T_3 + a (T_2 - T_3) - loss T_3,
#
# linear, s' = A s + B u, so its Jacobian is A. The process noise u_t ~ N(0, C_u) is added by
# the world (:func:`reverb_twin.core.plants.noisy_step`); an episode ends when the third room
# is 2 degC warm. The plant's default config, ``three_rooms.toml`` beside this script, holds its
# SA network (thermometers per room), the DT's requirement xi^2 and the rest.

import sys
from pathlib import Path
from typing import ClassVar

import matplotlib.pyplot as plt
import numpy as np

from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import PLANTS
from reverb_twin.core.plants.base import Feature
from reverb_twin.core.random_streams import RandomSource, uniform
from reverb_twin.core.scheduling import voi_schedule
from reverb_twin.core.scheduling.base import meets_requirement
from reverb_twin.core.twin import DigitalTwin
from reverb_twin.core.world import World

HERE = Path(sys.argv[0]).resolve().parent  # examples/, run alone or by sphinx-gallery


class ThreeRooms:
    """Three rooms in a row, heated from the first: s = (T_1, T_2, T_3) [degC]."""

    name: ClassVar[str] = "three_rooms"
    features: ClassVar[tuple[Feature, ...]] = (
        Feature("room1", "degC"),
        Feature("room2", "degC"),
        Feature("room3", "degC"),
    )
    action_low: ClassVar[tuple[float, ...]] = (0.0,)  # heater off
    action_high: ClassVar[tuple[float, ...]] = (1.0,)  # full power
    max_episode_steps: ClassVar[int] = 300
    terminates_at_goal: ClassVar[bool] = True
    success_window: ClassVar[int] = 1
    default_config: ClassVar[str] = str(HERE / "three_rooms.toml")

    a, loss, b = 0.1, 0.01, 0.2  # coupling, loss to the outside, heater gain per QI
    A = np.array([[1 - a - loss, a, 0.0], [a, 1 - 2 * a - loss, a], [0.0, a, 1 - a - loss]])
    B = np.array([b, 0.0, 0.0])
    goal = 2.0

    def __init__(self, process_noise_cov: np.ndarray | None = None) -> None:
        default = np.diag([1e-4, 1e-4, 1e-4])
        self.process_noise_cov = (
            default if process_noise_cov is None else np.asarray(process_noise_cov, dtype=float)
        )

    @property
    def low(self) -> np.ndarray:
        return np.full(3, -10.0)

    @property
    def high(self) -> np.ndarray:
        return np.full(3, 10.0)

    def step(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """f(s) + B u for a batch: state (B, 3), heater (B, 1) -> next state (B, 3)."""
        heat = np.clip(np.asarray(action, dtype=float).reshape(len(state), -1)[:, 0], 0.0, 1.0)
        return state @ self.A.T + heat[:, None] * self.B

    def jacobian(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """d step / d state = A, (B, 3, 3)."""
        return np.broadcast_to(self.A, (len(state), 3, 3)).copy()

    def clip(self, state: np.ndarray) -> np.ndarray:
        return np.clip(state, self.low, self.high)

    def at_goal(self, state: np.ndarray) -> np.ndarray:
        return state[:, 2] >= self.goal

    def initial_state(self, n: int, rng: RandomSource) -> np.ndarray:
        """Every room U[-0.5, 0.5] degC off the outside."""
        return uniform(rng, n, (3,), -0.5, 0.5)

    def reward(self, state: np.ndarray, action: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """+10 on reaching the goal, minus the heating energy 0.1 u^2."""
        heat = np.asarray(action, dtype=float).reshape(len(state), -1)[:, 0]
        return np.where(self.at_goal(state), 10.0, 0.0) - 0.1 * heat**2


PLANTS.setdefault("three_rooms", ThreeRooms)  # from now on, plant.name = "three_rooms" works
config = load_config(overrides={"plant.name": "three_rooms"})
print(config.network.n_sensors, "SAs; xi^2 =", config.twin.dt_requirement)

# %%
# Algorithm 1 on one QI
# ---------------------
# Given the DT's prior covariance Psi_pr, Algorithm 1 (``voi_schedule``) adds, for the feature
# worst off, k* = argmax_k [Psi]_kk / xi_bar_k^2, the least noisy SA measuring it, and stops when
# diag(Psi) <= xi_bar^2 or C SAs report. Here the requirement is the DT's own xi^2 (eta = 1/xi^2);
# the prior is the reset's, 0.083 degC^2 per room.

twin = DigitalTwin(config, scheme="reverb", batch_size=1)
network = twin.network
prior = np.diag(config.twin.initial_variance)[None]
xi2 = np.array(config.twin.dt_requirement)[None]
schedule = voi_schedule(prior, network, xi2, config.twin.max_sensors)
chosen = schedule.order[0][schedule.order[0] >= 0]
print("chosen SAs, in order:", chosen, "measuring rooms", network.measures[chosen].argmax(axis=1))
print("posterior variances:", np.diagonal(schedule.posterior[0]).round(4))
assert meets_requirement(schedule.posterior, xi2).all()

# %%
# The twin in the loop
# --------------------
# 200 episodes side by side, for 120 QIs: the heater runs at full power until the DT
# *believes* the third room is 1.9 degC warm, then at a fifth. Each QI the world advances, the
# twin schedules SAs for the accuracy eta the controller asks (REVERB's scheme) and updates its
# belief with their readings; it never sees the true state. The controller asks for the DT's
# own requirement, eta = 1 / xi^2 = 100, and for eta = 1000 (a std of 0.03 degC) once it
# believes the third room is within 0.5 degC of the goal, as REVERB's agent learns to do near
# Mountain Car's.

episodes, steps = 200, 120
twin = DigitalTwin(config, scheme="reverb", batch_size=episodes)
world = World(twin.plant, twin.network)
rng = np.random.default_rng(0)
state = twin.plant.initial_state(episodes, rng)
twin.reset()
truth, mean, std, read = [], [], [], []
for _ in range(steps):
    believed = twin.mean[:, 2] if truth else np.zeros(episodes)
    action = np.where(believed < 1.9, 1.0, 0.2)[:, None]
    near = believed > ThreeRooms.goal - 0.5
    eta = np.repeat(np.where(near, 1e3, 1e2)[:, None], 3, axis=1)
    state = world.advance(state, action, rng)
    out = twin.step(action, eta, world.observer(state, rng), rng)
    truth.append(state.copy())
    mean.append(out.mean.copy())
    std.append(np.sqrt(np.diagonal(out.cov, axis1=1, axis2=2)))
    read.append(out.mask.sum(axis=1))
truth, mean, std, read = map(np.array, (truth, mean, std, read))  # (T, B, ...)

fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True, constrained_layout=True)
qi = np.arange(1, steps + 1)
for k, (ax, feature) in enumerate(zip(axes, ThreeRooms.features, strict=False)):
    ax.plot(qi, truth[:, 0, k], "k--", label="true (episode 0)")
    ax.plot(qi, mean[:, 0, k], color="tab:blue", label="belief mean")
    ax.fill_between(
        qi,
        mean[:, 0, k] - 2 * std[:, 0, k],
        mean[:, 0, k] + 2 * std[:, 0, k],
        color="tab:blue",
        alpha=0.3,
        label="belief ± 2 std",
    )
    ax.set_ylabel(f"{feature.name} [{feature.unit}]")
axes[2].axhline(ThreeRooms.goal, color="tab:green", linestyle=":", label="goal")
axes[0].legend(loc="lower right", ncols=2)
axes[3].plot(qi, read.mean(axis=1), color="tab:orange")
axes[3].set(xlabel="QI", ylabel="SAs read per QI\n(mean of 200)")
plt.show()

# %%
# The key result: the belief tracks all three rooms within the requirement (the RMSE over
# episodes and QIs, per room, against xi = 0.1 degC), and every episode reaches the goal.

rmse = np.sqrt(((mean - truth) ** 2).mean(axis=(0, 1)))
print("RMSE per room [degC]:", rmse.round(4), "SAs per QI:", read.mean().round(2))
assert (rmse**2 <= np.array(config.twin.dt_requirement)).all()
assert twin.plant.at_goal(truth.max(axis=0)).all()
