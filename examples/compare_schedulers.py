"""
Compare every scheduler on thousands of Monte Carlo runs
========================================================

Each scheme runs the same R episodes (run r starts from the same state under every scheme and
draws its sensor noise from its own stream), driven by the same energy-pumping controller, so
differences come from the scheduling alone. The gallery runs 1000 episodes per scheme; for the
README's 5000 (about 2 s per scheme on an idle core), run it with::

    python examples/compare_schedulers.py --runs 5000
"""

# %%
# Run every paper scheme
# ----------------------
# :func:`reverb_twin.studies.evaluation.compare_schemes` takes the schemes, a function that
# gives each its controller, the config and the number of runs, and returns each scheme's
# summary: the mean and 95% CI of every metric.

import argparse
import time

import matplotlib.pyplot as plt

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.loading import load_config
from reverb_twin.core.schemes import PAPER_SCHEMES, display_name
from reverb_twin.studies.evaluation import compare_schemes, comparison_table

parser = argparse.ArgumentParser(description="Compare every scheduler on Monte Carlo runs.")
parser.add_argument("--runs", type=int, default=1000)
parser.add_argument("--config", default=None, help="a TOML config (default: the paper's)")
args = parser.parse_args()

config = load_config(args.config)
start = time.perf_counter()
summaries = compare_schemes(
    PAPER_SCHEMES, lambda scheme: EnergyPumpingController(scheme, config), config, args.runs
)
print(comparison_table(summaries))
print(f"{len(PAPER_SCHEMES)} schemes x {args.runs} runs in {time.perf_counter() - start:.1f} s")

# %%
# Steps and power per scheme
# --------------------------
# Under one controller every scheme that filters its readings through the DT needs about the
# same QIs; Traditional, on raw readings, needs more. The power is the scheduling's: Error- and
# Cost-based read C = 10 SAs every QI, REVERB only what the requested accuracy needs.

fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
names = [display_name(s) for s in PAPER_SCHEMES]
for ax, metric, label in zip(
    axes, ("steps", "power_sum_w"), ("steps to goal [QIs]", "transmit power sum [W]"), strict=True
):
    means = [summaries[s][metric]["mean"] for s in PAPER_SCHEMES]
    errors = [
        [summaries[s][metric]["mean"] - summaries[s][metric]["low"] for s in PAPER_SCHEMES],
        [summaries[s][metric]["high"] - summaries[s][metric]["mean"] for s in PAPER_SCHEMES],
    ]
    ax.bar(names, means, yerr=errors, color="tab:blue")
    ax.set_ylabel(label)
    ax.tick_params(axis="x", rotation=30)
fig.suptitle(f"energy-pumping heuristic, {args.runs} runs per scheme, 95% CI")
plt.show()

# %%
# The key result: Error-based spends more than REVERB, and Traditional is the slowest.

steps = {s: summaries[s]["steps"]["mean"] for s in PAPER_SCHEMES}
assert summaries["error"]["power_sum_w"]["mean"] > 3 * summaries["reverb"]["power_sum_w"]["mean"]
assert max(steps, key=steps.get) == "traditional"
