"""The colour of each scheme in every figure: a figure concern, so it lives here and not in the
scheme registry (:mod:`reverb_twin.core.schemes`).

A scheme is drawn in its colour of :data:`SCHEME_COLORS` (the built-in schemes', and any a user
sets with :func:`set_scheme_color`), else the one it was registered with through the deprecated
``register_scheme(color=...)``, else the next of matplotlib's default cycle.
"""

from __future__ import annotations

from reverb_twin.core.schemes import registered_color

SCHEME_COLORS: dict[str, str] = {
    "reverb": "tab:blue",
    "perfect": "tab:green",
    "cost": "tab:orange",
    "error": "tab:red",
    "traditional": "tab:purple",
    "all": "tab:gray",
    "optimal": "tab:cyan",
    "energy": "tab:olive",
}
"""Scheme name -> a matplotlib colour."""


def set_scheme_color(name: str, color: str) -> None:
    """Draw scheme ``name`` in ``color`` (any matplotlib colour, e.g. ``"k"`` or ``"#1f77b4"``)
    in every figure; a user's module calls it beside ``register_scheme``."""
    from matplotlib.colors import is_color_like  # local: a plugin's import stays light

    if not isinstance(name, str) or not name:
        raise ValueError(f"scheme name {name!r} must be a non-empty string")
    if not is_color_like(color):
        raise ValueError(f"color {color!r} of scheme {name!r} is not a matplotlib colour")
    SCHEME_COLORS[name] = color


def scheme_color(scheme: str, index: int) -> str:
    """A scheme's colour (module doc), else the ``index``-th of matplotlib's default cycle."""
    return SCHEME_COLORS.get(scheme) or registered_color(scheme) or f"C{index % 10}"
