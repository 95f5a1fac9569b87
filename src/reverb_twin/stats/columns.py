"""The columns of an episode table: one row per Monte Carlo run, per-feature squared errors, and
the shadow schedulers' columns."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

SHADOW_SCHEMES = ("optimal", "energy")
"""The schedulers a run can be scored against on its own QIs: both deterministic (they draw
nothing), so a shadow never touches the run's random streams."""
GAP_REFERENCE = "optimal"
"""The scheduler the gaps are measured against: the least power that meets xi_bar^2."""
EQUAL_RTOL = 1e-9
"""Two powers of one QI are equal within this relative tolerance (of the reference's)."""

_SHADOW_PARTS = ("power_sum_w", "met_qis")
_GAP_PARTS = (
    "both_met_qis",
    "equal_qis",
    "transmit_qis",
    "transmit_equal_qis",
    "power_w",
    "optimal_power_w",
    "max_w",
    "max_ratio",
)


def compared_schedulers(shadow: Sequence[str]) -> tuple[str, ...]:
    """Whose gap to :data:`GAP_REFERENCE` the table holds: the run's own scheduler (``own``)
    and every other shadow; none without the reference among the shadows."""
    if GAP_REFERENCE not in shadow:
        return ()
    return ("own", *[s for s in shadow if s != GAP_REFERENCE])


def shadow_columns(shadow: Sequence[str]) -> list[str]:
    """The columns a run scored against the ``shadow`` schedulers adds, in order.

    Per shadow s (summed over the episode's QIs):

    ``shadow_<s>_power_sum_w``
        the power s would have spent on the run's own QIs [W];
    ``shadow_<s>_met_qis``
        the QIs where s's posterior meets xi_bar^2.

    Per scheduler c of :func:`compared_schedulers` (``own`` is the run's scheduler, Algorithm 1
    for REVERB), against optimal, over the QIs where both meet xi_bar^2 (equal constraint
    satisfaction):

    ``gap_<c>_both_met_qis``
        those QIs;
    ``gap_<c>_equal_qis``
        those of them where c's power equals optimal's (to :data:`EQUAL_RTOL` relative);
    ``gap_<c>_transmit_qis``, ``gap_<c>_transmit_equal_qis``
        the same two counts over the QIs where optimal transmits (the prior alone does not
        meet xi_bar^2), where choosing is not trivial;
    ``gap_<c>_power_w``, ``gap_<c>_optimal_power_w``
        c's power and optimal's, summed over them [W];
    ``gap_<c>_max_w``
        the largest c power - optimal power on one of them [W] (0 with none);
    ``gap_<c>_max_ratio``
        the largest c power / optimal power on one of them where optimal transmits (1 with
        none; a QI where optimal needs nobody shows in ``max_w`` alone).
    """
    columns = [f"shadow_{s}_{part}" for s in shadow for part in _SHADOW_PARTS]
    return columns + [f"gap_{c}_{part}" for c in compared_schedulers(shadow) for part in _GAP_PARTS]


def shadows_of(columns: Iterable[str]) -> tuple[str, ...]:
    """The shadow schedulers whose columns an episode table has (() for an unshadowed run)."""
    present = set(columns)
    return tuple(s for s in SHADOW_SCHEMES if f"shadow_{s}_power_sum_w" in present)


def episode_columns(features: Sequence[str], shadow: Sequence[str] = ()) -> list[str]:
    """The columns of an episode table, in order, for a plant with these feature names and a
    run scored against the ``shadow`` schedulers (:func:`shadow_columns`, last)."""
    return [*_run_columns(features), *shadow_columns(shadow)]


def _run_columns(features: Sequence[str]) -> list[str]:
    return [
        "scheme",
        "run",
        "seed",
        "success",
        "goal_share",
        "steps",
        "power_sum_w",
        "energy_j",
        "sensors_per_qi",
        *[f"rmse_{name}" for name in features],
        "requirement_share",
        "env_return",
        "shaped_return",
    ]
