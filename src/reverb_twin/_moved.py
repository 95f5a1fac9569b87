"""The module paths of 0.2, kept as deprecated aliases of their homes in the layered packages.

``from reverb_twin.config import load_config`` still works: importing an old path gives a module
that looks each name up in the new module(s) and warns once (DeprecationWarning) with the new
path. The aliases go in 0.4. New code imports from the new paths (CHANGELOG, "Moved").
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings
from typing import Any

MOVED: dict[str, tuple[str, ...]] = {
    "reverb_twin.config": (
        "reverb_twin.core.config.schema",
        "reverb_twin.core.config.checks",
        "reverb_twin.core.loading",
        "reverb_twin.core.validation",
    ),
    "reverb_twin.gaussian": ("reverb_twin.core.random_streams",),
    "reverb_twin.plants": ("reverb_twin.core.plants",),
    "reverb_twin.plants.base": ("reverb_twin.core.plants.base",),
    "reverb_twin.plants.mountain_car": ("reverb_twin.core.plants.mountain_car",),
    "reverb_twin.plants.pendulum": ("reverb_twin.core.plants.pendulum",),
    "reverb_twin.channel": ("reverb_twin.core.radio.channel",),
    "reverb_twin.sensors": ("reverb_twin.core.radio.sensors",),
    "reverb_twin.ekf": ("reverb_twin.core.ekf",),
    "reverb_twin.beliefs": ("reverb_twin.core.beliefs",),
    "reverb_twin.scheduling": ("reverb_twin.core.scheduling",),
    "reverb_twin.optimal": ("reverb_twin.core.scheduling.optimal",),
    "reverb_twin.energy": ("reverb_twin.core.scheduling.energy",),
    "reverb_twin.schemes": ("reverb_twin.core.schemes",),
    "reverb_twin.world": ("reverb_twin.core.world",),
    "reverb_twin.twin": ("reverb_twin.core.twin",),
    "reverb_twin.envs.engine": ("reverb_twin.core.engine",),
    "reverb_twin.atomic": ("reverb_twin.results.atomic",),
    "reverb_twin.lock": ("reverb_twin.results.lock",),
    "reverb_twin.experiments": ("reverb_twin.studies",),
    "reverb_twin.experiments.evaluation": ("reverb_twin.studies.evaluation",),
    "reverb_twin.experiments.reproduce": ("reverb_twin.studies.reproduce",),
    "reverb_twin.experiments.montecarlo": (
        "reverb_twin.simulation.montecarlo",
        "reverb_twin.stats.state_space",
    ),
    "reverb_twin.experiments.backends": ("reverb_twin.simulation.backends",),
    "reverb_twin.experiments.metrics": (
        "reverb_twin.stats.metrics",
        "reverb_twin.results.summaries",
    ),
    "reverb_twin.experiments.figures": ("reverb_twin.reporting.figures",),
    "reverb_twin.experiments.report": ("reverb_twin.reporting.report",),
    "reverb_twin.experiments.sweep": ("reverb_twin.studies.sweep",),
    "reverb_twin.experiments.calibration": ("reverb_twin.studies.calibration",),
    "reverb_twin.experiments.calibration.controller": (
        "reverb_twin.agents.state_only",
        "reverb_twin.studies.calibration.spec",
    ),
    "reverb_twin.experiments.paper": ("reverb_twin.reporting.paper",),
    "reverb_twin.experiments.storage": (
        "reverb_twin.results.storage",
        "reverb_twin.results.errors",
    ),
    "reverb_twin.experiments.tables": ("reverb_twin.results.tables",),
    "reverb_twin.experiments.results_folder": ("reverb_twin.results.folder",),
    "reverb_twin.experiments.accumulator": (
        "reverb_twin.simulation.accumulator",
        "reverb_twin.stats.columns",
    ),
    "reverb_twin.experiments.markdown": ("reverb_twin.reporting.markdown",),
}
"""Each old path and the new module(s) that hold its names, in the order they are searched."""

_MOVED_PACKAGES = {
    "reverb_twin.experiments.sweep.": "reverb_twin.studies.sweep.",
    "reverb_twin.experiments.calibration.": "reverb_twin.studies.calibration.",
    "reverb_twin.experiments.paper.": "reverb_twin.reporting.paper.",
}
"""Old packages whose modules kept their names: every module below moved with them."""


def new_homes(old: str) -> tuple[str, ...] | None:
    """Where the names of the old module path ``old`` live now; None for a path that did not
    move."""
    if old in MOVED:
        return MOVED[old]
    for prefix, home in _MOVED_PACKAGES.items():
        if old.startswith(prefix):
            return (home + old.removeprefix(prefix),)
    return None


class _MovedModule(types.ModuleType):
    """An old module path: every name is looked up in its new homes, in order."""

    _homes: tuple[str, ...] = ()

    def __getattr__(self, name: str) -> Any:
        for home in self._homes:
            module = importlib.import_module(home)
            if hasattr(module, name):
                return getattr(module, name)
        raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")


class _MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds the old paths of :data:`MOVED`, and nothing else."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Any:
        if new_homes(fullname) is None:
            return None
        is_package = any(other.startswith(fullname + ".") for other in MOVED)
        return importlib.machinery.ModuleSpec(fullname, self, is_package=is_package)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        module = _MovedModule(spec.name)
        module._homes = new_homes(spec.name)
        return module

    def exec_module(self, module: types.ModuleType) -> None:
        if module.__spec__ is not None and module.__spec__.submodule_search_locations is not None:
            module.__path__ = []
        warnings.warn(
            f"{module.__name__} is deprecated and goes in 0.4: import from "
            f"{' or '.join(new_homes(module.__name__))}",
            DeprecationWarning,
            stacklevel=2,
        )


def install() -> None:
    """Put the finder on ``sys.meta_path`` once (``import reverb_twin`` calls this)."""
    if not any(isinstance(finder, _MovedFinder) for finder in sys.meta_path):
        sys.meta_path.append(_MovedFinder())
