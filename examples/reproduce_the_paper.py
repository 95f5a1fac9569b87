"""
Reproduce the paper and read the report
=======================================

``reverb-twin reproduce`` runs Monte Carlo episodes of every scheme with the shipped policies
(five training seeds each), then writes a results folder: the episodes as Parquet, the summary
(mean and 95% CI of every metric), Figs. 3-5 and ``report.md``, which compares our numbers with
the paper's and checks the acceptance criteria. The committed full reproduction
(``docs/results``) ran 1000 runs per scheme; here a small one runs in seconds.
"""

# %%
# Run it
# ------
# From the command line this is ::
#
#     reverb-twin reproduce --runs 20 --schemes reverb perfect error --out results
#
# and from Python, :func:`reverb_twin.studies.reproduce.reproduce`. The folder goes to a
# temporary directory, so that this example writes nothing into the repository.

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

from reverb_twin.studies.reproduce import reproduce

workdir = Path(tempfile.mkdtemp(prefix="reverb-reproduce-"))
folder = reproduce(
    workdir / "results",
    runs=20,
    schemes=["reverb", "perfect", "error"],
    progress=False,
    log=lambda message: None,
)
print(sorted(path.name for path in folder.iterdir()))

# %%
# The summary table
# -----------------
# ``summary.csv`` holds one row per scheme and, per metric, its mean and 95% CI (``_low``,
# ``_high``); ``summary.json`` the same with the across-seed intervals.

summary = pd.read_csv(folder / "summary.csv").set_index("scheme")
columns = ["steps_mean", "power_sum_w_mean", "sensors_per_qi_mean", "mrmse_position_mean"]
print(summary[columns].round(4).to_string())

# %%
# The report
# ----------
# ``report.md`` starts with how the folder was made (command, git revision, runs, seed) and
# goes on with the summary and the paper's checks, each with its verdict. With 20 runs the CIs
# are wide, and the checks that need a scheme not run here say so; they are meant for the
# full 1000 runs of every scheme.

report = (folder / "report.md").read_text()
print("\n".join(report.splitlines()[:8]))
checks = [line for line in report.splitlines() if line.startswith("- **") or "checks" in line]
print("\n".join(checks[:12]))

# %%
# A figure of the folder
# ----------------------
# Fig. 4 (power consumption and MRMSE per scheme), as ``reproduce`` drew it.

image = plt.imread(folder / "fig4_power_mrmse.png")
fig, ax = plt.subplots(figsize=(10, 10 * image.shape[0] / image.shape[1]))
ax.imshow(image)
ax.set_axis_off()
plt.show()

# %%
# The paper's headline, in these 20 runs: Error-based, which reads C = 10 SAs every QI, spends
# several times REVERB's power, and REVERB, which reads about one, is about as fast as Perfect,
# which sees the true state.

power = summary["power_sum_w_mean"]
steps = summary["steps_mean"]
print(f"Error-based / REVERB power: {power['error'] / power['reverb']:.1f}x")
print(f"REVERB / Perfect steps: {steps['reverb'] / steps['perfect']:.2f}x")
assert power["error"] > 3 * power["reverb"]
assert steps["reverb"] < 1.1 * steps["perfect"]
