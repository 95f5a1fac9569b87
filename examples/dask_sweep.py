"""
A sweep on a local Dask cluster
===============================

A sweep runs a grid of scenarios: each point's schemes are trained once (or use the shipped
policies, or the heuristic) and evaluated over many Monte Carlo runs. Only the driver writes;
the tasks run on local processes or on a Dask cluster, with the same results. Here a tiny sweep
runs on a two-worker ``dask.distributed.LocalCluster``; the last section shows how the same
spec runs on Slurm or Kubernetes.
"""

# %%
# The spec
# --------
# A spec is a TOML file: schemes, training seeds, runs per point, the evaluation seed, the
# controller and a ``[grid]`` of dotted config fields, crossed. This one asks how the transmit
# power of REVERB and Error-based grows with the path-loss exponent alpha (the power of Lemma 1
# grows as d^alpha), under the energy-pumping heuristic so that nothing is trained: 3 points x
# 2 schemes x 100 runs. ``examples/sweeps/`` holds three full-size specs.

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
from dask.distributed import LocalCluster

from reverb_twin.studies.sweep.runner import run_sweep

workdir = Path(tempfile.mkdtemp(prefix="reverb-sweep-"))
spec = workdir / "pathloss.toml"
spec.write_text(
    """
schemes = ["reverb", "error"]
seeds = [0]
runs = 100
eval_seed = 1000
controller = "heuristic"

[grid]
"channel.path_loss_exponent" = [2.0, 3.0, 3.5]
"""
)

# %%
# Run it on Dask
# --------------
# The driver (this process) sends each point to the cluster and writes each finished point
# atomically to ``points/<id>.parquet``; ``--resume`` after an interruption runs only the points
# that did not finish. From the command line, with a scheduler already running::
#
#     reverb-twin sweep pathloss.toml --out sweeps/pathloss --backend dask --scheduler tcp://...
#
# (without ``--scheduler``, ``--backend dask`` starts a LocalCluster itself).
#
# The two workers here are threads of this process (``processes=False``), so that the script
# runs as it is; workers in processes of their own, Dask's default, start this script anew in
# each, which then needs its body under ``if __name__ == "__main__":``.

with LocalCluster(
    n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
) as cluster:
    print("scheduler:", cluster.scheduler_address)
    run_sweep(
        spec,
        workdir / "on-dask",
        backend="dask",
        scheduler=cluster.scheduler_address,
        progress=False,
        log=lambda message: None,
    )

# %%
# The results
# -----------
# ``summary.parquet`` has one row per point, scheme and metric (mean, 95% CI ``low`` and
# ``high``, ``n`` episodes); ``episodes.parquet`` one row per point, scheme, seed and run.

summary = pd.read_parquet(workdir / "on-dask" / "summary.parquet")
power = summary[summary.metric == "power_sum_w"].pivot_table(
    index="channel.path_loss_exponent", columns="scheme", values="mean"
)
print(power)

fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
for scheme, color in (("reverb", "tab:blue"), ("error", "tab:red")):
    ax.semilogy(power.index, power[scheme], "o-", color=color, label=scheme)
ax.set(xlabel="path-loss exponent alpha", ylabel="transmit power sum [W]")
ax.legend()
plt.show()

# %%
# The same on local processes
# ---------------------------
# Every point's runs draw from their own seeded streams, so where the tasks ran does not
# change a number: ``--workers 1`` (here, one process) gives the same summary as Dask.

run_sweep(spec, workdir / "local", workers=1, progress=False, log=lambda message: None)
local = pd.read_parquet(workdir / "local" / "summary.parquet")
pd.testing.assert_frame_equal(summary, local)
assert (power["error"].diff().dropna() > 0).all()  # power grows with alpha
assert (power["error"] > power["reverb"]).all()

# %%
# The same spec on a cluster
# --------------------------
# Start Dask on the cluster and pass its scheduler's address; the driver stays where you run
# it. Every worker needs the same reverb-twin (and the modules of the spec's ``imports``)
# installed; on Dask a worker that dies costs only time, since its tasks are rerun.
#
# **Slurm**, with `dask-jobqueue <https://jobqueue.dask.org>`_
# (``pip install dask-jobqueue``)::
#
#     from dask_jobqueue import SLURMCluster
#     cluster = SLURMCluster(cores=1, processes=1, memory="4GB", walltime="04:00:00")
#     cluster.scale(jobs=32)                  # 32 one-core workers
#     print(cluster.scheduler_address)        # e.g. tcp://10.0.0.5:8786; keep this running
#
# **Kubernetes**, with `dask-kubernetes <https://kubernetes.dask.org>`_ (the operator
# installed)::
#
#     from dask_kubernetes.operator import KubeCluster
#     cluster = KubeCluster(name="reverb", image="your-registry/reverb-twin:0.2.0",
#                           n_workers=16,
#                           resources={"requests": {"cpu": "1", "memory": "4Gi"}})
#     print(cluster.scheduler_address)
#
# then, in either case::
#
#     reverb-twin sweep pathloss.toml --out sweeps/pathloss --backend dask \
#         --scheduler tcp://10.0.0.5:8786
#
# or ``run_sweep(spec, out, backend="dask", scheduler=cluster.scheduler_address)`` as above.
