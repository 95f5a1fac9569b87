"""A synthetic results folder in the runner's format, for tests of metrics, figures and report.

``make_fake_results(tmp_path, rng)`` writes ``manifest.json``, ``episodes/<scheme>.parquet``,
``trajectories/<scheme>.npz`` and ``state_space.npz`` as the Monte Carlo runner does (see
``reverb_twin.results.storage``). The episode rows come from per-scheme profiles chosen so
that the report's acceptance checks pass (``passing=True``) or fail (``passing=False``) with a
wide margin; the trajectories come from a small simulation of the mountain car with a
bang-bang controller and a scalar Kalman filter per feature, so the figures look like real ones.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from reverb_twin.core.loading import load_config
from reverb_twin.core.schemes import PAPER_SCHEMES as SCHEMES
from reverb_twin.results.storage import (
    STATE_SPACE,
    TRAJECTORIES,
    atomic_save_npz,
    episode_writer,
    make_manifest,
    read_manifest,
    record_scheme,
    sha256_file,
    write_manifest,
)
from reverb_twin.results.summaries import episodes_path
from reverb_twin.results.tables import read_table, write_table
from reverb_twin.stats.columns import episode_columns

XI2 = np.array([0.01, 0.001])
FEATURES = np.array(["position", "velocity"])
EPISODE_COLUMNS = episode_columns(FEATURES.tolist())
M_PER_FEATURE = 10
C = 10

# scheme -> (steps mean, steps std, success prob., power per episode [W], rmse pos, rmse vel)
PASSING = {
    "reverb": (76.0, 3.0, 1.0, 1.1, 0.018, 0.0025),
    "perfect": (75.0, 3.0, 1.0, 0.0, 0.0, 0.0),
    "cost": (78.0, 3.0, 1.0, 4.0, 0.02, 0.003),
    "error": (77.0, 3.0, 1.0, 6.0, 0.015, 0.002),
    "traditional": (140.0, 15.0, 1.0, 5.4, 0.06, 0.02),
}
FAILING = {
    **PASSING,
    "reverb": (110.0, 5.0, 0.9, 3.0, 0.15, 0.05),
    "traditional": (115.0, 5.0, 1.0, 5.4, 0.06, 0.02),
}


Profile = tuple[float, float, float, float, float, float]


def _episode_rows(
    schemes: Sequence[str],
    runs: int,
    rng: np.random.Generator,
    passing: bool,
    profiles: Mapping[str, Profile] | None = None,
) -> list[dict]:
    profiles = {**(PASSING if passing else FAILING), **(profiles or {})}
    rows = []
    for scheme in schemes:
        steps_mean, steps_std, p_success, power, rmse_p, rmse_v = profiles[scheme]
        for run in range(runs):
            success = bool(rng.random() < p_success) if p_success < 1 else True
            steps = int(np.clip(rng.normal(steps_mean, steps_std), 50, 998)) if success else 999
            power_sum = power * steps / steps_mean * rng.uniform(0.9, 1.1)
            mean_eta = 1e4 if scheme == "reverb" else 0.0
            env_return = (100.0 if success else 0.0) - 0.1 * 0.8 * steps
            rows.append(
                {
                    "scheme": scheme,
                    "run": run,
                    "seed": 1000 + run,
                    "success": int(success),
                    "goal_share": float(success),
                    "steps": steps,
                    "power_sum_w": power_sum,
                    "energy_j": power_sum * 5e-3,
                    "sensors_per_qi": power_sum / steps / 0.02,
                    "rmse_position": rmse_p * rng.uniform(0.8, 1.2),
                    "rmse_velocity": rmse_v * rng.uniform(0.8, 1.2),
                    "requirement_share": rng.uniform(0.9, 1.0),
                    "env_return": env_return,
                    "shaped_return": env_return - 5e-6 * mean_eta * steps,
                }
            )
    return rows


def _simulate(scheme: str, x0: float, rng: np.random.Generator, limit: int = 400) -> dict:
    """One episode: the car, a bang-bang policy on the belief, and a scalar KF per feature."""
    m = 2 * M_PER_FEATURE
    sensor_std = np.concatenate(
        [np.linspace(0.01, 0.1, M_PER_FEATURE), np.linspace(0.001, 0.01, M_PER_FEATURE)]
    )
    sensor_power = np.linspace(0.005, 0.05, m)
    q = np.array([3e-4, 3e-6])  # larger than the config's, so that sensors are needed
    x, v = x0, 0.0
    var = np.array([0.0033, 1e-8])
    out = {k: [] for k in ("true_state", "mean", "variance", "xi2_bar", "action", "eta", "mask")}
    out["power"] = []
    for _ in range(limit):
        var = var + q
        if scheme == "reverb":
            progress = (x + 1.2) / 1.8
            eta = 10 ** (1.0 + 4.0 * progress + rng.normal(0, 0.3, 2)) * np.array([1.0, 10.0])
            xi2_bar = np.minimum(XI2, 1.0 / eta)
        else:
            eta = np.full(2, np.nan)
            xi2_bar = XI2.copy()
        mask = np.zeros(m, bool)
        if scheme == "perfect":
            var = np.zeros(2)
        elif scheme == "traditional":
            for k in range(2):
                mask[k * M_PER_FEATURE + rng.integers(M_PER_FEATURE)] = True
            var = np.array([sensor_std[mask][k] ** 2 for k in range(2)])
        else:
            for k in range(2):
                block = range(k * M_PER_FEATURE, (k + 1) * M_PER_FEATURE)
                # best sensors first, until the requirement or C/2 per feature is reached
                for j in block:
                    if scheme == "reverb" and var[k] <= xi2_bar[k]:
                        break
                    if mask.sum() >= C or (scheme != "reverb" and j - block[0] >= C // 2):
                        break
                    mask[j] = True
                    var[k] = 1.0 / (1.0 / var[k] + 1.0 / sensor_std[j] ** 2)
        mean = np.array([x, v]) + rng.normal(0.0, np.sqrt(var))
        force = 1.0 if mean[1] > 0 else -1.0
        if scheme == "traditional" and rng.random() < 0.2:
            force = -force  # noisy readings: wrong pushes make the episode longer
        for key, value in (
            ("true_state", [x, v]),
            ("mean", mean),
            ("variance", var.copy()),
            ("xi2_bar", xi2_bar),
            ("action", [force]),
            ("eta", eta),
            ("mask", mask),
            ("power", float(sensor_power[mask].sum())),
        ):
            out[key].append(value)
        v = float(np.clip(v + 0.0015 * force - 0.0025 * np.cos(3 * x), -0.07, 0.07))
        x = float(np.clip(x + v, -1.2, 0.6))
        if x <= -1.2 and v < 0:
            v = 0.0
        if x >= 0.45:
            break
    return {k: np.asarray(val) for k, val in out.items()}


def _state_space(
    rng: np.random.Generator, passing: bool, episodes: int = 30
) -> dict[str, np.ndarray]:
    """REVERB's grid from simulated episodes: it selects more SAs near the goal when ``passing``,
    else the same number (2) in every QI and never asks for accuracy."""
    p_edges = np.linspace(-1.2, 0.6, 19)
    v_edges = np.linspace(-0.07, 0.07, 15)
    shape = (len(p_edges) - 1, len(v_edges) - 1)
    sums = {k: np.zeros(shape) for k in ("sum_std_x", "sum_std_y", "sum_sensors", "sum_asks")}
    count = np.zeros(shape, np.int64)
    for _ in range(episodes):
        ep = _simulate("reverb", float(rng.uniform(-0.6, -0.4)), rng)
        i = np.clip(np.digitize(ep["true_state"][:, 0], p_edges) - 1, 0, shape[0] - 1)
        j = np.clip(np.digitize(ep["true_state"][:, 1], v_edges) - 1, 0, shape[1] - 1)
        np.add.at(count, (i, j), 1)
        np.add.at(sums["sum_std_x"], (i, j), np.sqrt(ep["xi2_bar"][:, 0]))
        np.add.at(sums["sum_std_y"], (i, j), np.sqrt(ep["xi2_bar"][:, 1]))
        np.add.at(sums["sum_sensors"], (i, j), ep["mask"].sum(axis=1))
        np.add.at(sums["sum_asks"], (i, j), (ep["xi2_bar"] < XI2).any(axis=1))
    if not passing:
        sums["sum_sensors"] = 2.0 * count
        sums["sum_asks"] = np.zeros(shape)
    edges = {"x_edges": p_edges, "y_edges": v_edges}
    return {"feature_names": FEATURES, **edges, "count": count, **sums}


def make_fake_results(
    tmp_path: Path,
    rng: np.random.Generator,
    schemes: Sequence[str] = SCHEMES,
    runs: int = 20,
    passing: bool = True,
    trajectories: bool = True,
    state_space: bool = True,
    chunk_rows: int | None = None,
    profiles: Mapping[str, Profile] | None = None,
) -> Path:
    """Write a fake results folder under ``tmp_path`` and return it (no summary or figures).
    ``profiles`` adds or replaces schemes' profiles (as :data:`PASSING`'s), e.g. for the
    fixed-eta schemes.

    Each scheme is recorded as the runner records it: its files with their checksums, its
    episode table written chunk by chunk through ``storage.episode_writer`` (one Parquet row
    group of ``chunk_rows`` rows each; default: one chunk)."""
    folder = Path(tmp_path) / "results"
    config = load_config()
    manifest = make_manifest(config, runs=runs, seed=7, schemes=schemes, controller="fake")
    write_manifest(folder, manifest)
    rows = _episode_rows(schemes, runs, rng, passing, profiles)
    x0 = float(rng.uniform(-0.6, -0.4))
    for scheme in schemes:
        mine = [r for r in rows if r["scheme"] == scheme]
        columns = {c: np.array([r[c] for r in mine]) for c in EPISODE_COLUMNS}
        files = [write_episodes(episodes_path(folder, scheme), columns, chunk_rows)]
        if trajectories:
            # the same initial state and seed for every scheme, as the runner does
            episode = _simulate(scheme, x0, np.random.default_rng(11))
            arrays = {f"run_0/{k}": val for k, val in episode.items()}
            path = folder / TRAJECTORIES / f"{scheme}.npz"
            files.append(atomic_save_npz(path, feature_names=FEATURES, xi2=XI2, **arrays))
        if scheme == "reverb" and state_space:
            files.append(atomic_save_npz(folder / STATE_SPACE, **_state_space(rng, passing)))
        record_scheme(folder, scheme, files, (0, runs), f"fake policy for {scheme}")
    return folder


Columns = dict[str, np.ndarray]


def write_episodes(path: Path, columns: Mapping[str, np.ndarray], chunk_rows: int | None) -> Path:
    """An episode table written as the runner writes one: chunk by chunk (``chunk_rows`` rows
    each; None: all at once), in run order."""
    with episode_writer(path) as writer:
        if chunk_rows is None:
            writer.write(columns)
        else:
            for start in range(0, len(columns["run"]), chunk_rows):
                writer.write({k: v[start : start + chunk_rows] for k, v in columns.items()})
    return path


def read_csv(path: Path, numeric: bool = True) -> list[dict]:
    """A CSV with a header read back into dicts; with ``numeric``, numbers as int or float (as
    a person's spreadsheet would read ``summary.csv``)."""
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    return [{k: _number(v) for k, v in row.items()} for row in rows] if numeric else rows


def _number(text: str) -> int | float | str:
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def rewrite_episodes(folder: Path, scheme: str, edit: Callable[[Columns], Columns]) -> Path:
    """Replace a scheme's episode table by ``edit`` of its columns, as a valid Parquet file, and
    record its new checksum: a writer bug that the checksum alone cannot catch."""
    path = episodes_path(folder, scheme)
    write_table(path, edit(read_table(path)))
    manifest = read_manifest(folder)
    manifest["completed"][scheme]["files"][f"episodes/{scheme}.parquet"] = sha256_file(path)
    write_manifest(folder, manifest)
    return path
