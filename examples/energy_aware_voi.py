"""
Energy-aware VoI scheduling: REVERB, energy and optimal
=======================================================

Algorithm 1 (REVERB) meets the requirement with the least-noisy SAs, whatever their distance.
The ``energy`` scheme (:mod:`reverb_twin.core.scheduling.energy`) greedily minimizes the paper's
weighted objective, eq. scheduling_problema,

    (1 - alpha) * sum_k max(Psi_kk / xi_bar_k^2 - 1, 0)  +  alpha * sum_{m in Q} p_m / p_ref,

with alpha the config's ``twin.energy_weight`` (``--alpha`` here), and ``optimal``
(:mod:`reverb_twin.core.scheduling.optimal`) meets the requirement at the least total Lemma 1
power there is. All three run the same runs, driven by the energy-pumping controller asking for
eta = ``--eta`` right of position -0.3. The gallery runs 500 runs; the README's figures are
from::

    python examples/energy_aware_voi.py --runs 2000 --alpha 0.2 --eta 1e5
"""

# %%
# Run the three schedulers
# ------------------------

import argparse

import matplotlib.pyplot as plt

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.loading import load_config
from reverb_twin.core.schemes import display_name
from reverb_twin.studies.evaluation import compare_schemes, comparison_table

parser = argparse.ArgumentParser(description="REVERB against the energy and optimal schemes.")
parser.add_argument("--runs", type=int, default=500)
parser.add_argument("--alpha", type=float, default=0.2, help="twin.energy_weight")
parser.add_argument(
    "--eta",
    type=float,
    default=1e5,
    help="the accuracy the controller requests right of position -0.3",
)
args = parser.parse_args()

schemes = ("reverb", "energy", "optimal")
config = load_config(overrides={"twin.energy_weight": args.alpha})
summaries = compare_schemes(
    schemes,
    lambda scheme: EnergyPumpingController(scheme, config, eta_near_goal=args.eta, near_goal=-0.3),
    config,
    args.runs,
)
print(comparison_table(summaries))

# %%
# Power against position error
# ----------------------------
# Each scheme's mean power and position RMSE with their 95% CIs. ``energy`` reads fewer SAs,
# at a slightly larger position error, for a fraction of REVERB's power; ``optimal`` meets the
# requirement at the least power where C SAs can and, where they cannot (eta = 1e5 asks for
# more than any C SAs give), buys the most accurate set C allows.

fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
for scheme, color in zip(schemes, ("tab:blue", "tab:green", "tab:purple"), strict=True):
    power, rmse = summaries[scheme]["power_sum_w"], summaries[scheme]["mrmse_position"]
    ax.errorbar(
        power["mean"],
        rmse["mean"],
        xerr=[[power["mean"] - power["low"]], [power["high"] - power["mean"]]],
        yerr=[[rmse["mean"] - rmse["low"]], [rmse["high"] - rmse["mean"]]],
        fmt="o",
        color=color,
        label=display_name(scheme),
    )
ax.set(xlabel="transmit power sum [W]", ylabel="MRMSE position [m]")
ax.set_title(f"alpha = {args.alpha}, eta = {args.eta:g} right of x = -0.3, {args.runs} runs")
ax.legend()
plt.show()

# %%
# The key result: the energy-weighted scheduler spends less than Algorithm 1.

assert summaries["energy"]["power_sum_w"]["mean"] < summaries["reverb"]["power_sum_w"]["mean"]
