"""The paper's evaluation in one call: Monte Carlo runs of every scheme, then tables, figures and
a report (Section V). This is what ``reverb-twin reproduce`` runs.

Results are written scheme by scheme, each file atomically, under the folder's lock (one writer
per folder). A scheme's Monte Carlo chunks may run on any backend; its episodes stream into
``episodes/<scheme>.parquet`` chunk by chunk in run order, so memory holds one chunk whatever the
number of runs. For each finished scheme the manifest records its rows, run indices, controller
and the sha256 of every file it wrote, so ``resume=True`` keeps exactly the schemes whose data
prove them complete and reruns the rest, saying why. The folder follows the rule of every
results folder (:mod:`reverb_twin.results.lifecycle`): a folder that holds results is refused
unless ``resume`` or ``force``, one of another experiment (config, runs, seed or controller)
unless ``force``, and one of another command always.

Beside the paper's five schemes it runs ``optimal`` and ``energy`` with their own policies, and
REVERB's runs are scored against both on REVERB's own QIs (shadow scheduling,
:func:`reverb_twin.simulation.montecarlo.default_shadow`): the report's optimality gap of
Algorithm 1, which thus measures the scheduler alone under REVERB's policy.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from reverb_twin.agents import load_policy, shipped_policy_path
from reverb_twin.agents.base import Controller
from reverb_twin.agents.resolver import ControllerSource, resolve_controller, source_named
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import check_scheme
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import make_plant
from reverb_twin.core.plants.base import feature_names
from reverb_twin.core.radio.sensors import network_from_config
from reverb_twin.core.schemes import REPRODUCE_SCHEMES
from reverb_twin.reporting import figures, report
from reverb_twin.results import storage, summaries
from reverb_twin.results.formats import REPRODUCE
from reverb_twin.results.lifecycle import Previous, open_results
from reverb_twin.simulation.backends import Backend
from reverb_twin.simulation.montecarlo import (
    MonteCarloResult,
    check_memory,
    check_runs,
    default_shadow,
    run_monte_carlo,
)
from reverb_twin.stats.columns import SHADOW_SCHEMES

CONTROLLERS = ("shipped", "train", "heuristic")
"""How every scheme acts (controller sources, :mod:`reverb_twin.agents.resolver`); a scheme given
a policy file (``policy_files``) acts with that instead."""
GAP_RUNS = 20
"""Runs whose trajectories a shadowed scheme keeps (run 0 onwards), the QIs of the optimality
gap figure; every other scheme keeps run 0's."""
STATE_SPACE_SCHEME = "reverb"
"""Whose state-space grid ``state_space.npz`` keeps (Fig. 3(d)-(f)): the folder holds one, and
optimal and energy, whose agents ask for accuracy too, have grids of their own."""
POLICIES = "policies"
EPISODE_BYTES = 24
"""Disk an episode row takes in Parquet at least: Mountain Car's take about 40 bytes (zstd)."""


def check_disk(out: Path, runs: int, schemes: int) -> int:
    """Refuse, before any work, episode tables that cannot fit on the disk of ``out``; returns
    the bytes they need at least. (Memory does not grow with the runs: they are streamed.)"""
    needed = runs * schemes * EPISODE_BYTES
    where = next(p for p in (out.absolute(), *out.absolute().parents) if p.exists())
    free = shutil.disk_usage(where).free
    if needed > free:
        raise ValueError(
            f"runs = {runs} needs about {needed / 2**30:.1f} GiB of disk for {schemes} "
            f"schemes' episodes, more than {where} has free ({free / 2**30:.1f} GiB): allowed "
            f"up to about {free // (schemes * EPISODE_BYTES):,} runs"
        )
    return needed


def controller_id(how: str, policy_files: Mapping[str, Path]) -> str:
    """The controller of a whole run, as the manifest records it: ``how``, then each scheme
    evaluated with a given policy file, by the file's sha256 (its name may be reused)."""
    given = [f"{s}=policy file {storage.sha256_file(p)[:16]}" for s, p in policy_files.items()]
    return "; ".join([how, *sorted(given)])


def _ready_controller(
    scheme: str, how: ControllerSource, config: Config, policy_files: Mapping[str, Path]
) -> Controller | None:
    """The controller of a scheme that needs no training: a given policy file, the shipped
    policy or the heuristic; None for a scheme that is to be trained here."""
    if scheme in policy_files:
        return resolve_controller(ControllerSource("file", policy_files[scheme]), scheme, config)
    if how.kind == "train":
        return None
    return resolve_controller(how, scheme, config)


def _trained_controller(
    scheme: str,
    config: Config,
    seed: int,
    out: Path,
    trained: dict[str, str],
    log: Callable[[str], None],
    progress: bool,
) -> Controller:
    """A policy trained here, reused on resume only if its sha256 is the one recorded."""
    from reverb_twin.agents.ppo import train  # local: torch only when training

    path = out / POLICIES / f"{scheme}.zip"
    if path.is_file() and scheme in trained:
        if storage.sha256_file(path) == trained[scheme]:
            return load_policy(path, config, scheme)
        log(f"retraining {scheme}: {path} is not the policy trained here (sha256 differs)")
    policy = train(scheme, config, seed=seed, progress=progress)
    policy.save(path)
    trained[scheme] = storage.sha256_file(path)
    manifest = storage.read_manifest(out)
    manifest["trained_policies"] = trained
    storage.write_manifest(out, manifest)
    return policy


def _run_scheme(
    out: Path,
    scheme: str,
    agent: Controller,
    config: Config,
    runs: int,
    seed: int,
    backend: Backend | None,
    progress: bool,
    log: Callable[[str], None],
) -> list[Path]:
    """Run one scheme's Monte Carlo, its episodes streamed to their table in run order, then
    write its trajectories and state-space grid; returns the paths of the files written.

    REVERB's runs are also scored against optimal and energy on its own QIs
    (:func:`default_shadow`), and keep the first :data:`GAP_RUNS` runs' trajectories."""
    path = summaries.episodes_path(out, scheme)
    shadow = default_shadow(scheme)
    with storage.episode_writer(path) as writer:
        result = run_monte_carlo(
            scheme,
            agent,
            config,
            runs,
            seed=seed,
            record=range(min(runs, GAP_RUNS)) if shadow else (0,),
            progress=progress,
            log=log,
            backend=backend,
            on_chunk=writer.write,
            shadow=shadow,
        )
    return [path, *_save_extras(out, result, config)]


def _save_extras(out: Path, result: MonteCarloResult, config: Config) -> list[Path]:
    """Write a finished scheme's trajectories and (REVERB's) state-space grid; their paths.

    Beside the runs' arrays, the trajectory file holds the feature names, xi^2 and which
    features each SA measures (``sensor_measures``, (M, K)), so that a run's ``order`` (the SAs
    chosen per QI) tells their features."""
    plant = make_plant(config.plant.name, config.plant.process_noise_cov)
    arrays = {
        "feature_names": np.array(feature_names(plant)),
        "xi2": np.array(config.twin.dt_requirement),
        "sensor_measures": network_from_config(config).measures,
    }
    arrays |= {
        f"run_{run}/{key}": value
        for run, trace in result.trajectories.items()
        for key, value in trace.items()
    }
    files = [storage.atomic_save_npz(out / storage.TRAJECTORIES / f"{result.scheme}.npz", **arrays)]
    if result.state_space is not None and result.scheme == STATE_SPACE_SCHEME:
        files.append(
            storage.atomic_save_npz(out / storage.STATE_SPACE, **result.state_space.arrays())
        )
    return files


def _verified(
    out: Path, schemes: Sequence[str], previous: Previous, log: Callable[[str], None]
) -> dict:
    """The finished schemes of the folder's manifest whose data prove them complete."""
    if previous.manifest is None:
        if previous.problem:
            log(f"rerunning every scheme: {previous.problem}")
        return {}
    done = {}
    for scheme, record in storage.scheme_records(previous.manifest).items():
        if scheme not in schemes:
            continue
        problem = summaries.check_scheme_results(out, scheme, record)
        if problem:
            log(f"rerunning {scheme}: {problem}")
        else:
            done[scheme] = record
    return done


OUTPUTS = (
    storage.EPISODES,
    storage.TRAJECTORIES,
    storage.STATE_SPACE,
    summaries.SUMMARY_CSV,
    summaries.SUMMARY_JSON,
    report.REPORT,
    *figures.FIGURES,
)
"""What ``reproduce`` writes beside its manifest and the policies it trains: what ``force``
deletes."""


def default_schemes(
    plant: str, controller: str = "shipped", log: Callable[[str], None] = print
) -> list[str]:
    """:data:`~reverb_twin.core.schemes.REPRODUCE_SCHEMES`; with the shipped controller, those the
    package ships a policy of for ``plant`` (the paper's five at least), saying which it leaves
    out."""
    if controller != "shipped":
        return list(REPRODUCE_SCHEMES)
    shipped = [s for s in REPRODUCE_SCHEMES if shipped_policy_path(s, plant).is_file()]
    left_out = [s for s in REPRODUCE_SCHEMES if s not in shipped]
    if left_out:
        log(
            f"{', '.join(left_out)}: no shipped policy for {plant}; left out (--train, or "
            "--schemes with --policy SCHEME=FILE, runs them)"
        )
    return shipped


def reproduce(
    out: str | Path = "results",
    runs: int = 1000,
    schemes: Sequence[str] | None = None,
    seed: int = 0,
    controller: str = "shipped",
    resume: bool = False,
    force: bool = False,
    config: Config | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
    command: str | None = None,
    policy_files: Mapping[str, str | Path] | None = None,
    backend: Backend | None = None,
) -> Path:
    """Run every scheme, write its episodes, then the summary, the figures and report.md.

    ``schemes`` defaults to :func:`default_schemes`. ``controller`` is how every scheme acts
    (:data:`CONTROLLERS`); ``policy_files`` maps a
    scheme to a policy file that replaces it for that scheme. ``command`` is the command line
    recorded in the manifest and shown in the report. The Monte Carlo chunks run on
    ``backend`` (None: in this process; the results are the same on every backend); training,
    if any, runs here.
    """
    config = config or load_config()
    if schemes is None:
        schemes = default_schemes(config.plant.name, controller, log)
    schemes = [check_scheme(s) for s in dict.fromkeys(schemes)]
    how = source_named(controller, allowed=CONTROLLERS)
    policy_files = {check_scheme(s): Path(p) for s, p in (policy_files or {}).items()}
    # Every controller that needs no training is built now, so a bad policy file or a
    # controller unfit for the plant is refused before anything is written.
    ready = {s: _ready_controller(s, how, config, policy_files) for s in schemes}
    check_runs(runs)
    workers = backend.workers if backend else 1
    check_memory(runs, config, keep_columns=False, workers=workers, shadow=SHADOW_SCHEMES)
    out = Path(out)
    check_disk(out, runs, len(schemes))
    identity = controller_id(controller, policy_files)
    manifest = storage.make_manifest(config, runs, seed, schemes, identity, command=command)
    with open_results(out, REPRODUCE, manifest, OUTPUTS, resume, force, command) as previous:
        done = _verified(out, schemes, previous, log)
        if done:
            log(f"resuming in {out}: {', '.join(done)} verified complete")
        trained = previous.manifest.get("trained_policies", {}) if previous.manifest else {}
        manifest["completed"] = {s: r.to_json() for s, r in done.items()}
        manifest["trained_policies"] = trained
        storage.write_manifest(out, manifest)
        started = time.perf_counter()
        for scheme in schemes:
            if scheme in done:
                continue
            agent = ready[scheme] or _trained_controller(
                scheme, config, seed, out, trained, log, progress
            )
            files = _run_scheme(out, scheme, agent, config, runs, seed, backend, progress, log)
            manifest = storage.record_scheme(
                out, scheme, files, (0, runs), agent.describe(), command
            )
        manifest["wall_seconds"] = round(time.perf_counter() - started, 2)
        storage.write_manifest(out, manifest)
        report.write_outputs(out, log)
    return out
