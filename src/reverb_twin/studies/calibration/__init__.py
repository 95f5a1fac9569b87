"""Calibration: fit the config fields the paper leaves out to the paper's figures of the
schemes that involve no REVERB learning, with Optuna (``reverb-twin calibrate``).

:mod:`.spec` reads a spec and its fixed controller of every trial (built by
:mod:`reverb_twin.agents.resolver`), :mod:`.objective` what a trial measures and its loss,
:mod:`.scoring` scores configs on a backend, :mod:`.study` keeps the Optuna study in its
journal, :mod:`.sensitivity` scans each parameter at the best point, and :mod:`.runner` drives
it all; :mod:`.outputs`, :mod:`.figures` and :mod:`.report` write the results.
"""

from reverb_twin.studies.calibration.runner import run_calibration
from reverb_twin.studies.calibration.spec import CalibrationSpec, load_calibration_spec

__all__ = ["CalibrationSpec", "load_calibration_spec", "run_calibration"]
