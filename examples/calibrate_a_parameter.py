"""
Calibrate a parameter to a target figure
========================================

The paper leaves some of its set-up unstated; ``reverb-twin calibrate`` fits such fields to the
paper's figures with Optuna (TPE). The shipped default was calibrated this way (300 trials,
eight parameters, four targets; ``docs/calibration``). Here one parameter, the path-loss
exponent alpha, is fitted so that Error-based spends the paper's 5.98 W per episode, in a few
trials.
"""

# %%
# The spec
# --------
# A calibration spec names the parameters (a range each, optionally log or integer), the targets
# (a scheme's metric, optionally relative to another scheme's) and how each trial is scored: the
# controller, the Monte Carlo runs and their seed (the same runs in every trial: common random
# numbers). The loss is the weighted sum of the squared log residuals,
# sum_i w_i log(figure_i / target_i)^2.

import json
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

from reverb_twin.studies.calibration.runner import run_calibration

workdir = Path(tempfile.mkdtemp(prefix="reverb-calibrate-"))
spec = workdir / "alpha.toml"
spec.write_text(
    """
controller = "heuristic"   # the energy-pumping heuristic: no policy to train or load
runs = 50                  # Monte Carlo runs per trial
eval_seed = 1000
trials = 10
sampler_seed = 0
startup_trials = 4         # random trials before TPE models
sensitivity_points = 3     # a scan of each parameter around the best, for the elasticities

[parameters."channel.path_loss_exponent"]
low = 2.5
high = 3.0

[[targets]]
scheme = "error"
metric = "power_sum_w"
value = 5.98
"""
)

# %%
# Run it
# ------
# From the command line: ``reverb-twin calibrate alpha.toml --out DIR [--trials N]
# [--workers N] [--resume]``. The study is journalled, so ``--resume`` continues it with more
# trials.

out = run_calibration(spec, workdir / "out", workers=1, progress=False, log=lambda message: None)
result = json.loads((out / "calibration.json").read_text())
best = result["best"]["parameters"]["channel.path_loss_exponent"]
(target,) = result["targets"]
print(f"best alpha = {best:.3f}: Error-based spends {target['fitted']:.2f} W (target 5.98 W)")
print(f"elasticity d ln(power) / d ln(alpha): {result['elasticities'][0]['elasticity']:.1f}")

# %%
# The trials
# ----------
# ``trials.parquet`` holds every trial's parameters, loss and metrics; ``sensitivity.parquet``
# the scan around the best point. Error-based's power grows steeply with alpha (its SAs lie up
# to 20 m from the access point, and Lemma 1's power grows as d^alpha).

trials = pd.read_parquet(out / "trials.parquet")
scan = pd.read_parquet(out / "sensitivity.parquet")
fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
ax.plot(scan["value"], scan["figure"], "s", color="0.6", label="sensitivity scan")
ax.scatter(
    trials["channel.path_loss_exponent"],
    trials["error.power_sum_w"],
    c=trials["number"],
    cmap="viridis",
    label="trials (colour: order)",
)
ax.axhline(5.98, color="tab:red", linestyle="--", label="target: 5.98 W")
ax.axvline(best, color="black", linestyle=":", label=f"best alpha = {best:.3f}")
ax.set(xlabel="path-loss exponent alpha", ylabel="Error-based power sum [W]")
ax.legend()
plt.show()

# %%
# The folder also has ``report.md`` and the figures ``history.png``, ``sensitivity.png`` and
# ``residuals.png``. The key result: the best trial meets the target within 10% (a log
# residual under 0.1), and it is the trial of least loss.

assert abs(target["residual"]) < 0.10
assert result["best"]["loss"] == trials["loss"].min()
