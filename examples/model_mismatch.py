"""
Model mismatch: where REVERB asks for accuracy
==============================================

In the default scenario the true car has a velocity-proportional drag c, drawn per episode,
c ~ U[0, 0.02], which the twin never sees: its model assumes c = 0.01 and covers the rest with an
inflated process noise (a robust belief). A twin that is wrong about its plant cannot coast on
its own prediction, so REVERB's agent asks for accuracy, eta, where the task needs it: near the
goal. The DT requires xi^2 = (0.01, 0.001) (position, velocity); the agent asks for more than
that wherever 1 / eta < xi^2 for some feature, i.e. eta > 1 / xi^2 = (100, 1000).
"""

# %%
# REVERB's runs, and its state-space grid
# ---------------------------------------
# ``reproduce`` keeps, for REVERB, sums over a 24 x 24 grid of (position, velocity): QIs,
# requested std, SAs read and ``sum_asks``, the QIs whose eta asks for more than the DT
# requires. That is the data of Fig. 3(d)-(f); here with the shipped REVERB policies (five
# training seeds) on 60 runs.

import tempfile
from pathlib import Path

import gymnasium
import matplotlib.pyplot as plt
import numpy as np

from reverb_twin.agents import load_policy, shipped_policy_path
from reverb_twin.core.loading import load_config
from reverb_twin.results.folder import ResultsFolder
from reverb_twin.studies.reproduce import reproduce

config = load_config()
print(
    "true drag range:", config.plant.parameter_ranges, "twin's model:", config.twin.model_parameters
)
folder = reproduce(
    Path(tempfile.mkdtemp(prefix="reverb-mismatch-")) / "results",
    runs=60,
    schemes=["reverb"],
    progress=False,
    log=lambda message: None,
)
grid = ResultsFolder(folder).state_space()

# %%
# Where it asks
# -------------
# Per bin, the share of REVERB's QIs that ask for more accuracy than the DT requires, and the
# mean number of SAs read. Far from the goal (left) the twin's prediction suffices and the agent
# keeps eta low; as the car climbs towards the goal at x = 0.45 it asks, and the DT reads SAs.

with np.errstate(invalid="ignore", divide="ignore"):
    asks = grid.sum_asks / grid.count
    sensors = grid.sum_sensors / grid.count
fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
for ax, values, title in zip(
    axes,
    (asks, sensors),
    ("share of QIs asking eta > 1 / xi^2", "SAs read per QI"),
    strict=True,
):
    mesh = ax.pcolormesh(grid.x_edges, grid.y_edges, values.T, cmap="viridis", shading="flat")
    fig.colorbar(mesh, ax=ax)
    ax.axvline(0.45, color="white", linestyle="--", linewidth=1)
    ax.set(xlabel="position [m]", ylabel="velocity [m/QI]", title=title)
fig.suptitle("REVERB under the drag mismatch, 60 runs (dashed: the goal)")
plt.show()

# %%
# One episode: eta against eta_min
# --------------------------------
# The shipped REVERB policy (training seed 0) drives one episode of the Gymnasium env; its
# action is the push and one eta per feature, on a log scale between eta_min = 1 and
# eta_max = 1e6. Dotted: 1 / xi^2, above which the agent asks for more than the DT requires.
# It asks in the first QIs, while the reset's prior is wide, then keeps eta at eta_min as the car
# swings, and asks again, up to eta_max, on the last climb to the goal.

policy = load_policy(shipped_policy_path("reverb"), config, "reverb")
env = gymnasium.make("reverb_twin.envs:reverb_twin/MountainCarTwin-v0", scheme="reverb")
observation, _ = env.reset(seed=3)
positions, etas, done = [], [], False
while not done:
    observation, _, terminated, truncated, info = env.step(policy.act(observation)[0])
    positions.append(info["true_state"][0])
    etas.append(info["eta"])
    done = terminated or truncated
positions, etas = np.array(positions), np.array(etas)

fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, constrained_layout=True)
top.plot(positions, color="black")
top.axhline(0.45, color="black", linestyle="--", linewidth=1)
top.set(ylabel="position [m]", title=f"one episode, {len(positions)} QIs")
colors = ("tab:blue", "tab:orange")
for k, (name, color) in enumerate(zip(("position", "velocity"), colors, strict=True)):
    bottom.semilogy(etas[:, k], color=color, label=f"eta, {name}")
    bottom.axhline(1 / config.twin.dt_requirement[k], color=color, linestyle=":")
bottom.axhline(config.agent.eta_min, color="0.4", linestyle="--", label="eta_min")
bottom.set(xlabel="QI", ylabel="requested accuracy eta")
bottom.legend(loc="upper left")
plt.show()

# %%
# The key result, as the report's check: REVERB asks for more accuracy than the DT requires on
# at least 10% of its QIs, and it asks more near the goal (x >= 0) than far from it (x < -0.5).

centres = (grid.x_edges[:-1] + grid.x_edges[1:]) / 2
near, far = centres >= 0.0, centres < -0.5
share = grid.sum_asks.sum() / grid.count.sum()
share_near = grid.sum_asks[near].sum() / grid.count[near].sum()
share_far = grid.sum_asks[far].sum() / grid.count[far].sum()
print(f"asks on {share:.1%} of QIs: {share_near:.1%} near the goal, {share_far:.1%} far from it")
assert share >= 0.10
assert share_near > share_far
