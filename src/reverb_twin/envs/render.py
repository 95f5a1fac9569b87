"""``rgb_array`` frames of one episode of a twin env, drawn with matplotlib's Agg canvas.

A frame shows, for any number K of features:

- one panel per feature, named with its unit from the plant: the true state (dashed black), the
  DT's belief mean (blue) and its mean +- 2 std (blue band), over the plant's state bounds;
- the SA layout: every SA at its distance to the access point, in the row of each feature it
  measures; the SAs scheduled this QI are filled orange, the others hollow grey.

A plant may add its own picture of the state: if it has a method
``draw(ax, state, belief_mean)`` (a matplotlib Axes, the true state (K,) and the belief mean
(K,)), it is called on an extra panel across the top. No plant needs one.

Only the Agg canvas is used (no pyplot, no display), so frames draw on a headless machine and
Gymnasium's ``RecordVideo`` can record them.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.plants.base import Feature

SIZE_INCHES, DPI = (8.0, 6.0), 80  # 640 x 480 pixels, the same for every frame of a video
BELIEF, TRUTH, SCHEDULED, IDLE = "tab:blue", "black", "tab:orange", "0.6"


def _limits(low: float, high: float, values: np.ndarray) -> tuple[float, float]:
    """The plant's bounds for a feature, or, where one is infinite, the span of ``values``."""
    if np.isfinite(low) and np.isfinite(high):
        return low, high
    finite = values[np.isfinite(values)]
    centre, half = (finite.mean(), np.ptp(finite) / 2 + 1.0) if finite.size else (0.0, 1.0)
    return (
        low if np.isfinite(low) else centre - half,
        high if np.isfinite(high) else centre + half,
    )


def draw_feature(
    ax: Axes, feature: Feature, bounds: tuple[float, float], true: float, mean: float, std: float
) -> None:
    """One feature: its true value and the belief's mean +- 2 std over the plant's bounds."""
    ax.axvspan(mean - 2 * std, mean + 2 * std, color=BELIEF, alpha=0.3, label="belief ± 2 std")
    ax.axvline(mean, color=BELIEF, lw=2, label="belief mean")
    ax.axvline(true, color=TRUTH, lw=2, ls="--", label="true state")
    ax.set_xlim(*_limits(*bounds, np.array([true, mean - 2 * std, mean + 2 * std])))
    ax.set_yticks([])
    ax.set_title(f"{feature.name} [{feature.unit}]", loc="left", fontsize=10)
    ax.tick_params(labelsize=8)


def draw_sensors(
    ax: Axes,
    features: tuple[Feature, ...],
    measures: np.ndarray,
    distance: np.ndarray,
    selected: np.ndarray,
    capacity: int,
) -> None:
    """The SA layout: SA m at (d_m, k) for each feature k it measures; scheduled ones filled."""
    sa, feature = np.nonzero(measures)
    chosen = selected[sa]
    ax.scatter(
        distance[sa[~chosen]],
        feature[~chosen],
        s=40,
        facecolors="none",
        edgecolors=IDLE,
        label="idle",
    )
    ax.scatter(
        distance[sa[chosen]],
        feature[chosen],
        s=80,
        color=SCHEDULED,
        edgecolors=TRUTH,
        label="scheduled this QI",
    )
    ax.legend(loc="upper center", fontsize=7, ncols=2)
    ax.set_yticks(range(len(features)), [f.name for f in features], fontsize=9)
    ax.set_ylim(len(features) - 0.5, -0.5)
    ax.set_xlim(0.0, 1.05 * distance.max())
    ax.set_xlabel("distance to the access point [m]", fontsize=9)
    ax.set_title(
        f"scheduled SAs: {int(selected.sum())} of {len(selected)} (C = {capacity})", fontsize=10
    )
    ax.tick_params(labelsize=8)


class FrameRenderer:
    """Draws frames on one reused Agg figure (constant size, as a video needs)."""

    def __init__(self) -> None:
        self.figure = Figure(figsize=SIZE_INCHES, dpi=DPI, layout="constrained")
        self.canvas = FigureCanvasAgg(self.figure)

    def draw(self, engine: TwinEngine, episode: int, selected: np.ndarray | None) -> np.ndarray:
        """The frame (H, W, 3) uint8 of ``engine``'s episode ``episode``; ``selected`` (M,) are
        the SAs scheduled in its last QI (None right after a reset: none yet)."""
        plant, twin = engine.plant, engine.twin
        features, k = plant.features, engine.k
        true, mean = engine.true_state[episode], twin.mean[episode]
        std = np.sqrt(np.maximum(np.diagonal(twin.cov[episode]), 0.0))
        network = twin.network
        if selected is None:
            selected = np.zeros(network.n_sensors, dtype=bool)
        hook = getattr(plant, "draw", None)
        self.figure.clear()
        grid = self.figure.add_gridspec(k + (hook is not None), 2, width_ratios=(3, 2))
        if hook is not None:
            hook(self.figure.add_subplot(grid[0, :]), true.copy(), mean.copy())
        top = int(hook is not None)
        for i, feature in enumerate(features):
            ax = self.figure.add_subplot(grid[top + i, 0])
            bounds = (float(plant.low[i]), float(plant.high[i]))
            draw_feature(ax, feature, bounds, float(true[i]), float(mean[i]), float(std[i]))
        ax.legend(loc="lower left", fontsize=7, ncols=3)
        draw_sensors(
            self.figure.add_subplot(grid[top:, 1]),
            features,
            network.measures,
            network.distance,
            np.asarray(selected, dtype=bool),
            twin.max_sensors,
        )
        self.figure.suptitle(
            f"{plant.name} · {engine.scheme} · QI {int(engine.steps[episode])}", fontsize=11
        )
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
