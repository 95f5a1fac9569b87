"""Fig. 3(d)-(f)'s data: the requested accuracy and the SAs read, binned over two features."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reverb_twin.core.plants.base import Plant, feature_names

STATE_SPACE_ARRAYS = (
    "feature_names",
    "x_edges",
    "y_edges",
    "count",
    "sum_std_x",
    "sum_std_y",
    "sum_sensors",
    "sum_asks",
)
"""The arrays of ``state_space.npz``: the two features binned, their bin edges, QI counts and
per-bin sums of the requested std of each, of the SAs selected (Fig. 3(d)-(f)) and of the QIs
whose eta asks for more than the DT requires (1 / eta < xi^2 for some feature)."""

NEWER_STATE_SPACE_ARRAYS = ("sum_asks",)
"""Arrays a grid written before issue 17 lacks; a reader takes them as NaN (not measured)."""

STATE_SPACE_BINS = (24, 24)
"""Bins of the two-feature aggregation of Fig. 3(d)-(f), kept for the schemes whose agent asks
for accuracy (REVERB)."""


@dataclass
class StateSpaceGrid:
    """Sums over bins of two features (x, y) of the requested std of each and the SAs selected
    per QI: the data of Fig. 3(d)-(f). Sums are additive: the grid of a job is the sum of the
    grids of its chunks (:meth:`merge`)."""

    features: tuple[int, int]
    feature_names: tuple[str, str]
    x_edges: np.ndarray
    y_edges: np.ndarray
    count: np.ndarray = field(init=False)
    sum_std_x: np.ndarray = field(init=False)
    sum_std_y: np.ndarray = field(init=False)
    sum_sensors: np.ndarray = field(init=False)
    sum_asks: np.ndarray = field(init=False)

    @classmethod
    def over(cls, plant: Plant, features: tuple[int, int] = (0, 1)) -> StateSpaceGrid:
        """A grid over two distinct features of the plant (by index), spanning their bounds."""
        names = feature_names(plant)
        i, j = features
        if not (0 <= i < len(names) and 0 <= j < len(names)) or i == j:
            raise ValueError(
                f"state_space = {features!r} is out of range: allowed two distinct feature "
                f"indices in [0, {len(names) - 1}]"
            )
        return cls(
            (i, j),
            (names[i], names[j]),
            np.linspace(plant.low[i], plant.high[i], STATE_SPACE_BINS[0] + 1),
            np.linspace(plant.low[j], plant.high[j], STATE_SPACE_BINS[1] + 1),
        )

    def __post_init__(self) -> None:
        shape = (len(self.x_edges) - 1, len(self.y_edges) - 1)
        for name in _GRID_SUMS:
            setattr(self, name, np.zeros(shape))

    def _bin(self, edges: np.ndarray, values: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(edges, values, side="right") - 1, 0, len(edges) - 2)

    def add(
        self, state: np.ndarray, xi2_bar: np.ndarray, n_sensors: np.ndarray, asks: np.ndarray
    ) -> None:
        """Bin one QI of a batch: true states (B, K), xi_bar^2 (B, K), SAs selected (B,) and
        whether eta asked for more than the DT requires (B,) bool."""
        fx, fy = self.features
        cell = (self._bin(self.x_edges, state[:, fx]), self._bin(self.y_edges, state[:, fy]))
        np.add.at(self.count, cell, 1)
        np.add.at(self.sum_std_x, cell, np.sqrt(xi2_bar[:, fx]))
        np.add.at(self.sum_std_y, cell, np.sqrt(xi2_bar[:, fy]))
        np.add.at(self.sum_sensors, cell, n_sensors)
        np.add.at(self.sum_asks, cell, asks.astype(float))

    def merge(self, other: StateSpaceGrid) -> None:
        """Add the sums of another grid over the same bins (another chunk of runs)."""
        for name in _GRID_SUMS:
            mine = getattr(self, name)
            np.add(mine, getattr(other, name), out=mine)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays of ``state_space.npz``."""
        values = {name: getattr(self, name) for name in STATE_SPACE_ARRAYS[1:]}
        return {"feature_names": np.array(self.feature_names), **values}


_GRID_SUMS = ("count", "sum_std_x", "sum_std_y", "sum_sensors", "sum_asks")
