"""A results folder, read through one type instead of raw dicts.

:class:`ResultsFolder` answers what the figures, the report and ``plot`` ask of a folder: its
manifest (checked on reading), the plant and its features, units and goal lines, the DT
requirement, the capacity C, which schemes finished (with their records) and which did not, the
verified episodes and REVERB's state-space grid. A folder without a manifest (for example loose
figure data) answers with neutral defaults where it can.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.core.plants import PLANTS
from reverb_twin.core.plants.base import feature_names
from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.storage import (
    MANIFEST,
    STATE_SPACE,
    STATE_SPACE_ARRAYS,
    SchemeRecord,
    read_manifest,
    scheme_records,
)
from reverb_twin.results.summaries import read_episodes
from reverb_twin.stats.state_space import NEWER_STATE_SPACE_ARRAYS, StateSpaceGrid


class ResultsFolder:
    """The folder at ``path`` and what its manifest says."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    @property
    def has_manifest(self) -> bool:
        """Whether the folder holds a manifest file."""
        return (self.path / MANIFEST).is_file()

    @cached_property
    def manifest(self) -> dict[str, Any]:
        """The checked manifest (FileNotFoundError or ResultsDamagedError otherwise)."""
        return read_manifest(self.path)

    @property
    def config(self) -> dict[str, Any]:
        """The config the results were run with, as the manifest holds it ({} without one)."""
        return self.manifest["config"] if self.has_manifest else {}

    @cached_property
    def plant(self) -> Any:
        """The plant class the results were run with; None if unknown here (not registered)."""
        return PLANTS.get(self.config.get("plant", {}).get("name"))

    @property
    def features(self) -> list[str]:
        """The plant's feature names ([] when the plant is unknown)."""
        return list(feature_names(self.plant)) if self.plant is not None else []

    @property
    def units(self) -> dict[str, str]:
        """Each feature's unit."""
        return {f.name: f.unit for f in self.plant.features} if self.plant is not None else {}

    @property
    def goal_lines(self) -> dict[str, float]:
        """Feature values that mark the plant's goal (Mountain Car: position 0.45), if any."""
        return dict(getattr(self.plant, "goal_lines", {}))

    @property
    def xi2(self) -> dict[str, float]:
        """The DT requirement xi^2 of each feature."""
        requirement = self.config.get("twin", {}).get("dt_requirement") or []
        return dict(zip(self.features, (float(v) for v in requirement), strict=False))

    def xi2_array(self, k: int) -> np.ndarray | None:
        """xi^2 as an array of length k, or None if the config does not give k values."""
        requirement = self.config.get("twin", {}).get("dt_requirement")
        return np.asarray(requirement, float) if requirement and len(requirement) == k else None

    @property
    def max_sensors(self) -> int | None:
        """C, the capacity per QI."""
        value = self.config.get("twin", {}).get("max_sensors")
        return int(value) if isinstance(value, int) else None

    @property
    def records(self) -> dict[str, SchemeRecord]:
        """The finished schemes, in the order they finished."""
        return scheme_records(self.manifest)

    @property
    def unfinished(self) -> list[str]:
        """The planned schemes that have not finished."""
        return [s for s in self.manifest["schemes"] if s not in self.manifest["completed"]]

    def episodes(self, columns: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """The verified episode columns (all, or only ``columns``) of every finished scheme."""
        return read_episodes(self.path, columns)

    def state_space(self) -> StateSpaceGrid | None:
        """REVERB's state-space grid (``state_space.npz``, the data of Fig. 3(d)-(f)), or None if
        the folder has none. ResultsDamagedError, naming the file, if it is unreadable, lacks
        arrays, has sums whose shape disagrees with its edges, or bins features the plant lacks."""
        path = self.path / STATE_SPACE
        if not path.is_file():
            return None
        try:
            with np.load(path) as data:
                arrays = {name: np.asarray(data[name]) for name in data.files}
        except (OSError, ValueError, zipfile.BadZipFile) as err:
            raise ResultsDamagedError(f"{path} cannot be read: {err}") from None
        missing = [n for n in STATE_SPACE_ARRAYS if n not in arrays]
        if set(missing) - set(NEWER_STATE_SPACE_ARRAYS):
            raise ResultsDamagedError(f"{path} lacks the arrays {missing}")
        shape = (len(arrays["x_edges"]) - 1, len(arrays["y_edges"]) - 1)
        arrays |= {n: np.full(shape, np.nan) for n in missing}  # an older grid: not measured
        names = tuple(str(n) for n in arrays["feature_names"])
        if len(names) != 2 or not set(names) <= set(self.features):
            raise ResultsDamagedError(
                f"{path} bins the features {list(names)}: expected two of the plant's "
                f"{self.features}"
            )
        sums = STATE_SPACE_ARRAYS[3:]  # the QI counts and sums, after the names and edges
        bad = [name for name in sums if arrays[name].shape != shape]
        if bad:
            raise ResultsDamagedError(
                f"{path}: {bad} do not have the shape (len(x_edges) - 1, len(y_edges) - 1) = "
                f"{shape}"
            )
        features = (self.features.index(names[0]), self.features.index(names[1]))
        edges = (arrays["x_edges"].astype(float), arrays["y_edges"].astype(float))
        grid = StateSpaceGrid(features, names, *edges)
        for name in sums:
            setattr(grid, name, arrays[name].astype(float))
        return grid
