"""The paper's evaluation in one call: Monte Carlo runs of every scheme, then tables, figures and
a report (Section V). This is what ``reverb-twin reproduce`` runs.

Results are written scheme by scheme, each file atomically, and the manifest records which
schemes are complete, so an interrupted reproduction resumes with ``resume=True`` and loses
nothing already written. A folder that holds another experiment's results is refused unless
``force=True``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from reverb_twin.agents import EnergyPumpingController, load_policy, shipped_policy_path
from reverb_twin.agents.base import Controller
from reverb_twin.config import SCHEMES, Config, load_config
from reverb_twin.envs.engine import check_scheme
from reverb_twin.experiments import figures, metrics, report, storage
from reverb_twin.experiments.montecarlo import MonteCarloResult, check_runs, run_monte_carlo
from reverb_twin.plants import make_plant

CONTROLLERS = ("shipped", "train", "heuristic")


def _controller(
    scheme: str, how: str, config: Config, seed: int, out: Path, resume: bool, progress: bool
) -> Controller:
    """The controller a scheme is evaluated with: shipped policy, freshly trained, or heuristic."""
    if how == "heuristic":
        return EnergyPumpingController(scheme, config)
    if how == "shipped":
        return load_policy(shipped_policy_path(scheme), config, scheme)
    from reverb_twin.agents.ppo import train  # local: torch only when training

    path = out / "policies" / f"{scheme}.zip"
    if resume and path.is_file():
        return load_policy(path, config, scheme)
    policy = train(scheme, config, seed=seed, progress=progress)
    policy.save(path)
    return policy


def _save_scheme(out: Path, result: MonteCarloResult, config: Config) -> None:
    """Write one finished scheme: its trajectories, its state-space grid, and episodes.csv."""
    plant = make_plant(config.plant.name, config.plant.process_noise_cov)
    arrays = {
        "feature_names": np.array(plant.feature_names),
        "xi2": np.array(config.twin.dt_requirement),
    }
    arrays |= {
        f"run_{run}/{key}": value
        for run, trace in result.trajectories.items()
        for key, value in trace.items()
    }
    storage.atomic_save_npz(out / storage.TRAJECTORIES / f"{result.scheme}.npz", **arrays)
    if result.state_space is not None:
        storage.atomic_save_npz(out / storage.STATE_SPACE, **result.state_space.arrays())
    done = set(storage.completed_schemes(out))
    old = metrics.read_episodes(out) if (out / storage.EPISODES).is_file() else []
    kept = [row for row in old if row["scheme"] in done and row["scheme"] != result.scheme]
    storage.write_csv(out / storage.EPISODES, kept + result.rows, metrics.EPISODE_COLUMNS)


def reproduce(
    out: str | Path = "results",
    runs: int = 1000,
    schemes: Sequence[str] = SCHEMES,
    seed: int = 0,
    controller: str = "shipped",
    resume: bool = False,
    force: bool = False,
    config: Config | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
    command: str | None = None,
) -> Path:
    """Run every scheme, write episodes.csv, summary.csv/json, the figures and report.md.

    ``command`` is the command line recorded in the manifest and shown in the report.
    """
    config = config or load_config()
    schemes = [check_scheme(s) for s in dict.fromkeys(schemes)]
    if controller not in CONTROLLERS:
        raise ValueError(f"controller {controller!r} is unknown: allowed {CONTROLLERS}")
    check_runs(runs)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    conflicts = storage.check_compatible(out, config.fingerprint(), runs, seed, force)
    done = storage.completed_schemes(out) if resume and not conflicts else []
    if resume and done:
        log(f"resuming in {out}: {', '.join(done)} already complete")
    if not done:
        # Starting afresh: results of a previous experiment in this folder are discarded.
        for stale in (storage.EPISODES, storage.STATE_SPACE):
            (out / stale).unlink(missing_ok=True)
    kept = storage.read_manifest(out).get("policies", {}) if done else {}
    manifest = storage.make_manifest(config, runs, seed, schemes, policies=kept, completed=done)
    if command:
        manifest["command"] = command
    storage.write_manifest(out, manifest)
    started = time.perf_counter()
    for scheme in schemes:
        if scheme in done:
            continue
        agent = _controller(scheme, controller, config, seed, out, resume, progress)
        result = run_monte_carlo(scheme, agent, config, runs, seed=seed, progress=progress)
        _save_scheme(out, result, config)
        manifest = storage.mark_completed(out, scheme)
        manifest["policies"][scheme] = agent.describe()
        storage.write_manifest(out, manifest)
    manifest["wall_seconds"] = round(time.perf_counter() - started, 2)
    storage.write_manifest(out, manifest)
    metrics.write_summary(out)
    notes: list[str] = []
    drawn = figures.draw_all(out, notes)
    for note in notes:
        log(note)
    report.write_report(out)
    log(f"wrote {len(drawn)} figures, summary and report.md to {out}")
    return out
