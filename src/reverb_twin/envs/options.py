"""The options of an env's ``reset(options=...)``: the twin's envs take none.

An episode starts from the plant's own initial-state distribution
(``Plant.initial_state``, drawn from the episode's stream), so that a run's results depend on its
config and seed alone. An option, an initial state included, would start an episode neither
describes, so any is refused rather than ignored: ``None`` and ``{}`` (what Gymnasium's own
checks pass) are the only options accepted.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def check_reset_options(options: Any) -> None:
    """Refuse any reset option: a ValueError naming them (none is supported)."""
    if options is None:
        return
    if not isinstance(options, Mapping):
        raise ValueError(
            f"reset(options={type(options).__name__}): options must be a dict or None; "
            "this env takes no reset options (an episode starts from the plant's initial-state "
            "distribution)"
        )
    if options:
        names = ", ".join(sorted(repr(k) for k in options))
        raise ValueError(
            f"reset(options=...): unknown option {names}: this env takes no reset options "
            "(an episode starts from the plant's initial-state distribution)"
        )
