"""Small Markdown helpers for the reports: numbers to 3 significant digits, mean [95% CI]
cells and tables."""

from __future__ import annotations

from collections.abc import Mapping, Sequence


def g(value: float, digits: int = 3) -> str:
    """``value`` to ``digits`` significant digits."""
    return f"{value:.{digits}g}"


def ci(entry: Mapping[str, float], percent: bool = False) -> str:
    """A summary entry as 'mean [low, high]'."""
    if percent:
        return f"{entry['mean']:.1%} [{entry['low']:.1%}, {entry['high']:.1%}]"
    return f"{g(entry['mean'])} [{g(entry['low'])}, {g(entry['high'])}]"


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """Markdown table lines."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return lines
