"""
Your own scheduler as a scheme
==============================

A scheme is a scheduler (who reports this QI), a belief (what the DT makes of the readings) and
whether the agent asks for accuracy. Here we write a scheduler of our own, register it with
:func:`reverb_twin.core.schemes.register_scheme`, train a tiny PPO policy for it, and compare it
with the built-in schemes on the same Monte Carlo runs.
"""

# %%
# The scheduler
# -------------
# Algorithm 1 (REVERB's ``voi_schedule``) adds, for the feature worst off,
# k* = argmax_k [Psi]_kk / xi_bar_k^2, the *least noisy* SA that measures it. Ours adds the
# *nearest* one instead (the cheapest to hear, since the power of Lemma 1 grows as
# d^alpha), and stops, as Algorithm 1 does, when every feature meets the requirement or C SAs
# report. A scheduler receives the prior covariance (B, K, K), the SA network, the requirement
# xi_bar^2 (B, K) and C, and returns a :class:`~reverb_twin.core.scheduling.base.Schedule`; it
# never sees a reading.

import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.agents.ppo import train
from reverb_twin.core import ekf
from reverb_twin.core.loading import load_config
from reverb_twin.core.radio.sensors import SensorNetwork
from reverb_twin.core.scheduling.base import Schedule, check_inputs, meets_requirement
from reverb_twin.core.schemes import SCHEME_REGISTRY, register_scheme
from reverb_twin.studies.evaluation import compare_schemes, comparison_table, evaluate_controller


def nearest_first_schedule(
    prior_cov: np.ndarray,
    network: SensorNetwork,
    xi2_bar: np.ndarray,
    max_sensors: int,
    rng: np.random.Generator | None = None,
) -> Schedule:
    """Add the nearest unused SA measuring k* = argmax_k [Psi]_kk / xi_bar_k^2 until the
    requirement holds or C SAs report (Algorithm 1 with distance in place of noise)."""
    check_inputs(prior_cov, network, xi2_bar, max_sensors)
    b, m = len(prior_cov), network.n_sensors
    mask = np.zeros((b, m), dtype=bool)
    order = np.full((b, max_sensors), -1, dtype=np.int64)
    posterior = prior_cov.copy()
    for step in range(min(max_sensors, m)):
        ratio = np.diagonal(posterior, axis1=1, axis2=2) / xi2_bar  # (B, K)
        worst = ratio.argmax(axis=1)  # k* per episode
        candidates = network.measures[:, worst].T & ~mask  # (B, M): unused SAs measuring k*
        distance = np.where(candidates, network.distance, np.inf)
        pick = distance.argmin(axis=1)
        go = ~meets_requirement(posterior, xi2_bar) & np.isfinite(distance.min(axis=1))
        if not go.any():
            break
        mask[go, pick[go]] = True
        order[go, step] = pick[go]
        posterior = ekf.update_covariance(prior_cov, network.H, network.noise_cov, mask)
    return Schedule(mask, order, posterior)


# %%
# Register it
# -----------
# After this call the name ``nearest`` works wherever a scheme name does: the twin, the envs,
# training, policy files, the Monte Carlo runner, the figures and the report. Its agent asks for
# accuracy, as REVERB's does (``requests_accuracy=True``), and the DT keeps its EKF belief.
# From the command line, put the two definitions in a module and run
# ``reverb-twin --import my_schemes train --scheme nearest``.

if "nearest" not in SCHEME_REGISTRY:  # a second run in the same interpreter keeps the first
    register_scheme(
        "nearest",
        nearest_first_schedule,
        requests_accuracy=True,
        display_name="Nearest-first",
        chooses_by_power=True,  # it ranks by distance, so by power: a new channel, a new policy
    )
assert SCHEME_REGISTRY["nearest"].scheduler is nearest_first_schedule

# %%
# Train a tiny PPO policy
# -----------------------
# The paper's network ties noise to distance (the nearest SAs are also the least noisy), so
# there nearest-first and Algorithm 1 choose alike. ``examples/own_network.toml`` does not: its
# precise position encoder sits 18 m from the AP and a cheap position sensor 2 m from it.
#
# A few thousand timesteps take seconds; such a policy does not yet reach the goal (the shipped
# ones train for 20k-60k), but it is a policy file like any other (``policy.save(path)``).

here = Path(sys.argv[0]).resolve().parent  # examples/, run alone or by sphinx-gallery
config = load_config(here / "own_network.toml")
policy = train("nearest", config, seed=0, total_timesteps=2048, progress=False)
print(policy.describe())
trained = evaluate_controller("nearest", policy, config, episodes=4, progress=False)
steps, success = trained["steps"]["mean"], trained["success_rate"]["mean"]
print(f"tiny PPO: {steps:.0f} QIs, success {success:.0%}")
assert policy.scheme == "nearest"

# %%
# Compare with the built-in schemes
# ---------------------------------
# A fair comparison gives every scheme the same controller, the energy-pumping heuristic (push
# along the believed velocity; near the goal it asks for eta = 1e4), on the same runs: run r
# starts from the same state under each scheme and draws its noise from its own stream.

schemes = ("reverb", "nearest", "error", "cost")
summaries = compare_schemes(
    schemes, lambda scheme: EnergyPumpingController(scheme, config), config, runs=200
)
print(comparison_table(summaries))

# %%
# Power and position error per scheme. Nearest-first hears the cheap SA next to the AP first:
# it reads about twice as many SAs as REVERB, which goes to the far, precise encoder, at about
# half REVERB's power and the same position error. Error- and Cost-based read all C = 4 every
# QI.

fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), constrained_layout=True)
for ax, metric, label in zip(
    axes,
    ("power_sum_w", "mrmse_position"),
    ("transmit power sum [W]", "MRMSE position [m]"),
    strict=True,
):
    value = [summaries[s][metric]["mean"] for s in schemes]
    low = [summaries[s][metric]["mean"] - summaries[s][metric]["low"] for s in schemes]
    high = [summaries[s][metric]["high"] - summaries[s][metric]["mean"] for s in schemes]
    ax.bar(schemes, value, yerr=[low, high], color=["tab:blue", "tab:green", "tab:red", "0.5"])
    ax.set_ylabel(label)
fig.suptitle("energy-pumping heuristic, 200 runs, 95% CI")
plt.show()

# %%
# The key result: on this network nearest-first spends less than Algorithm 1 and reads more SAs.


def mean(scheme: str, metric: str) -> float:
    return summaries[scheme][metric]["mean"]


assert mean("nearest", "power_sum_w") < mean("reverb", "power_sum_w")
assert mean("nearest", "sensors_per_qi") > mean("reverb", "sensors_per_qi")
assert mean("nearest", "success_rate") > 0.9
