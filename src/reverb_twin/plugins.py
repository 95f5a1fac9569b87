"""A user's own schemes and plants, registered by importing their module.

A module registers what it adds when it is imported (``register_scheme``, or an entry in
``reverb_twin.core.plants.PLANTS``). The command line imports the modules named by ``--import
MODULE``
and every module or callable of the ``reverb_twin.plugins`` entry-point group of the installed
packages (a callable is called once loaded), so a package can plug in with one line of its
``pyproject.toml``::

    [project.entry-points."reverb_twin.plugins"]
    my_schemes = "my_package.schemes"
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable
from importlib import metadata

GROUP = "reverb_twin.plugins"


def import_modules(names: Iterable[str]) -> None:
    """Import each named module; a clear ValueError for one that cannot be imported."""
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as err:
            raise ValueError(f"--import {name}: cannot import it ({err})") from None


def load_entry_points(group: str = GROUP) -> list[str]:
    """Load every plugin of the entry-point ``group``; returns their names."""
    loaded = []
    for entry in metadata.entry_points(group=group):
        try:
            plugin = entry.load()
        except ImportError as err:
            message = f"plugin {entry.name!r} ({entry.value}) cannot be imported: {err}"
            raise ValueError(message) from None
        if callable(plugin):
            plugin()
        loaded.append(entry.name)
    return loaded
