"""Schedulers: which SAs report in a QI. Algorithm 1 (VoI, :mod:`.voi`), the paper's baselines
(:mod:`.baselines`), the exact minimum-power scheduler (:mod:`.optimal`) and the paper's
energy-weighted objective (:mod:`.energy`)."""

from reverb_twin.core.scheduling.base import Schedule, Scheduler, check_inputs, meets_requirement
from reverb_twin.core.scheduling.baselines import (
    all_schedule,
    cost_schedule,
    error_schedule,
    perfect_schedule,
    traditional_schedule,
)
from reverb_twin.core.scheduling.voi import voi_schedule

__all__ = [
    "Schedule",
    "Scheduler",
    "all_schedule",
    "check_inputs",
    "cost_schedule",
    "error_schedule",
    "meets_requirement",
    "perfect_schedule",
    "traditional_schedule",
    "voi_schedule",
]
