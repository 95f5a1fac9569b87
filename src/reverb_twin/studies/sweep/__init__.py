"""Scenario sweeps: a grid of configs, each point's schemes trained once and evaluated over many
Monte Carlo runs, on one machine or a Dask cluster, with results in Parquet.

``reverb-twin sweep SPEC.toml --out DIR`` runs :func:`run_sweep`; the spec format is described
in :mod:`~reverb_twin.studies.sweep.spec`, the folder in
:mod:`~reverb_twin.studies.sweep.manifest` and :mod:`~reverb_twin.studies.sweep.results`.
"""

from reverb_twin.studies.sweep.runner import run_sweep
from reverb_twin.studies.sweep.spec import SpecError, SweepSpec, load_spec

__all__ = ["SpecError", "SweepSpec", "load_spec", "run_sweep"]
