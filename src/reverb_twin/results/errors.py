"""The two ways a results folder can be refused."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    pass


class ResultsConflictError(ValueError):
    """A results folder already holds results of a different experiment."""


class ResultsDamagedError(ValueError):
    """A results file is missing, unreadable, or differs from what the manifest recorded."""
