"""The paper's evaluation in one call: Monte Carlo runs of every scheme, then tables, figures and
a report (Section V). This is what ``reverb-twin reproduce`` runs.

Each scheme's runs are split over its policies' training seeds (:func:`seed_run_ranges`): the
shipped seeds (:func:`~reverb_twin.agents.policy_file.shipped_seeds`), or ``train_seeds`` when
the study trains. A run keeps its own random stream by run index, so its episode is the same
whichever policy drives it. The report gives per-seed figures and their across-seed IQM.

Results are written scheme by scheme, each file atomically, under the folder's lock (one writer
per folder). The Monte Carlo chunks of all schemes go to the backend at once, so no worker
idles while one scheme's last chunk runs; each scheme's episodes stream into
``episodes/<scheme>.parquet`` chunk by chunk in run order, so memory holds a few chunks whatever
the number of runs, and the schemes are recorded in their order as they finish. For each
finished scheme the manifest records its rows, run indices, controller, the sha256 of every
file it wrote and, per training seed, the runs its policy drove and the policy file's sha256
(:class:`~reverb_twin.results.records.SeedPart`), so ``resume=True`` keeps exactly the schemes
whose data prove them complete and whose runs were driven by this run's policies, and reruns
the rest, saying why. The folder follows the rule of every
results folder (:mod:`reverb_twin.results.lifecycle`): a folder that holds results is refused
unless ``resume`` or ``force``, one of another experiment (config, runs, seed or controller)
unless ``force``, and one of another command always.

Beside the paper's five schemes it runs ``optimal`` and ``energy`` with their own policies, and
REVERB's runs are scored against both on REVERB's own QIs (shadow scheduling,
:func:`reverb_twin.simulation.montecarlo.default_shadow`): the report's optimality gap of
Algorithm 1, which thus measures the scheduler alone under REVERB's policy.
"""

from __future__ import annotations

import contextlib
import itertools
import shutil
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reverb_twin.agents import load_policy, shipped_seeds
from reverb_twin.agents.base import Controller
from reverb_twin.agents.policy_file import PolicyError, shipped_seed_path
from reverb_twin.agents.resolver import (
    ControllerSource,
    portable,
    resolve_controller,
    source_named,
)
from reverb_twin.agents.training_extra import require_training
from reverb_twin.core.config.checks import LEGACY_SEED, ConfigError, check_integer
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import check_scheme
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import make_plant
from reverb_twin.core.plants.base import feature_names
from reverb_twin.core.radio.sensors import network_from_config
from reverb_twin.core.schemes import ABLATION_SWEEP, REPRODUCE_SCHEMES
from reverb_twin.reporting import figures, report
from reverb_twin.results import storage, summaries
from reverb_twin.results.formats import REPRODUCE
from reverb_twin.results.lifecycle import Previous, open_results
from reverb_twin.results.records import SeedPart
from reverb_twin.simulation.backends import Backend
from reverb_twin.simulation.montecarlo import (
    ChunkTask,
    MonteCarloResult,
    check_memory,
    check_runs,
    chunk_tasks,
    default_shadow,
    state_space_grid,
    stream_jobs,
)
from reverb_twin.stats.columns import SHADOW_SCHEMES
from reverb_twin.stats.state_space import StateSpaceGrid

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
TRAIN_SEEDS = (0, 1, 2, 3, 4)
"""The training seeds ``reproduce --train`` trains each scheme with by default."""


def seed_run_ranges(runs: int, seeds: int) -> list[tuple[int, int]]:
    """The runs (first, stop) of each of ``seeds`` policies: seed j drives runs
    floor(j R / S) .. floor((j + 1) R / S) - 1, i.e. j R / S .. (j + 1) R / S - 1 when S
    divides R; otherwise the shares differ by one run at most. Needs R >= S."""
    check_runs(runs)
    check_runs(seeds)
    if runs < seeds:
        raise ValueError(
            f"runs = {runs} is out of range: allowed >= {seeds}, one run per training seed"
        )
    edges = [j * runs // seeds for j in range(seeds + 1)]
    return list(itertools.pairwise(edges))


def check_disk(out: Path, runs: int, schemes: int, tables: str = "schemes'") -> int:
    """Refuse, before any work, episode tables that cannot fit on the disk of ``out``: one row
    per run in each of ``schemes`` tables (said as ``tables``' episodes); returns the bytes they
    need at least. (Memory does not grow with the runs: they are streamed.)"""
    needed = runs * schemes * EPISODE_BYTES
    where = next(p for p in (out.absolute(), *out.absolute().parents) if p.exists())
    free = shutil.disk_usage(where).free
    if needed > free:
        raise ValueError(
            f"runs = {runs} needs about {needed / 2**30:.1f} GiB of disk for {schemes} "
            f"{tables} episodes, more than {where} has free ({free / 2**30:.1f} GiB): allowed "
            f"up to about {free // (schemes * EPISODE_BYTES):,} runs"
        )
    return needed


def controller_id(
    how: str, policy_files: Mapping[str, Path], train_seeds: Sequence[int] = TRAIN_SEEDS
) -> str:
    """The controller of a whole run, as the manifest records it: ``how`` (with its training
    seeds when the study trains), then each scheme evaluated with a given policy file, by the
    file's sha256 (its name may be reused). Which shipped seeds drove which runs is in each
    scheme's record (its parts), checked on resume."""
    if how == "train":
        how = f"train (seeds {', '.join(map(str, train_seeds))})"
    given = [f"{s}=policy file {storage.sha256_file(p)[:16]}" for s, p in policy_files.items()]
    return "; ".join([how, *sorted(given)])


@dataclass
class SeedPlan:
    """One policy of a scheme and the runs it drives: the policy of training ``seed`` (None:
    the heuristic, or a given policy file), ``controller`` (None: to be trained here) and its
    file's ``sha256`` (None: no file, or not trained yet)."""

    seed: int | None
    runs: tuple[int, int]
    controller: Controller | None
    sha256: str | None

    def part(self) -> SeedPart:
        """The manifest's record of this seed's share of the runs."""
        assert self.controller is not None
        return SeedPart(self.seed, self.runs, self.controller.describe(), self.sha256)


def check_train_seeds(seeds: Sequence[int]) -> tuple[int, ...]:
    """The training seeds, each once, in order; a one-line error for none or a bad one."""
    seeds = tuple(dict.fromkeys(check_integer("train_seeds", s, LEGACY_SEED) for s in seeds))
    if not seeds:
        raise ValueError("train_seeds is empty: allowed one training seed or more")
    return seeds


def _plan(
    scheme: str,
    how: ControllerSource,
    config: Config,
    policy_files: Mapping[str, Path],
    runs: int,
    train_seeds: Sequence[int],
) -> list[SeedPlan]:
    """Which policy drives which runs of ``scheme``, every one that needs no training built
    now: a given policy file or the heuristic drives every run, the shipped policies or those
    trained here (``train_seeds``) split the runs by seed (:func:`seed_run_ranges`)."""
    plant = config.plant.name
    if scheme in policy_files:
        path = policy_files[scheme]
        agent = resolve_controller(ControllerSource("file", path), scheme, config)
        return [SeedPlan(None, (0, runs), agent, storage.sha256_file(path))]
    if how.kind == "heuristic":
        return [SeedPlan(None, (0, runs), resolve_controller(how, scheme, config), None)]
    if how.kind == "train":
        ranges = seed_run_ranges(runs, len(train_seeds))
        return [SeedPlan(k, r, None, None) for k, r in zip(train_seeds, ranges, strict=True)]
    seeds = shipped_seeds(scheme, plant)
    if not seeds:
        raise PolicyError(f"no policy for {scheme!r} on {plant} is shipped")
    return [
        SeedPlan(
            k,
            r,
            resolve_controller(ControllerSource("shipped", seed=k), scheme, config),
            storage.sha256_file(shipped_seed_path(scheme, k, plant)),
        )
        for k, r in zip(seeds, seed_run_ranges(runs, len(seeds)), strict=True)
    ]


def trained_path(out: Path, scheme: str, seed: int) -> Path:
    """Where ``reproduce --train`` keeps a policy it trained: ``policies/<scheme>/seed<k>.zip``."""
    return out / POLICIES / scheme / f"seed{seed}.zip"


def _trained_key(scheme: str, seed: int) -> str:
    """The policy's key in the manifest's ``trained_policies`` (its path under policies/)."""
    return f"{scheme}/seed{seed}.zip"


def _kept_trained(out: Path, scheme: str, seed: int, trained: Mapping[str, str]) -> str | None:
    """The sha256 of the policy trained here earlier for (scheme, seed), if its file is still
    the one recorded; None otherwise (it is to be trained)."""
    path, digest = trained_path(out, scheme, seed), trained.get(_trained_key(scheme, seed))
    if digest is not None and path.is_file() and storage.sha256_file(path) == digest:
        return digest
    return None


def _train_plan(
    plan: SeedPlan,
    scheme: str,
    config: Config,
    out: Path,
    trained: dict[str, str],
    log: Callable[[str], None],
    progress: bool,
) -> None:
    """Give ``plan`` its policy trained here under its seed, reused on resume only if its
    sha256 is the one recorded."""
    from reverb_twin.agents.ppo import train  # local: torch only when training

    assert plan.seed is not None
    path, key = trained_path(out, scheme, plan.seed), _trained_key(scheme, plan.seed)
    digest = _kept_trained(out, scheme, plan.seed, trained)
    if digest is not None:
        plan.controller, plan.sha256 = load_policy(path, config, scheme), digest
        return
    if path.is_file() and key in trained:
        log(f"retraining {scheme} seed {plan.seed}: {path} is not the policy trained here")
    policy = train(scheme, config, seed=plan.seed, progress=progress)
    policy.save(path)
    trained[key] = storage.sha256_file(path)
    manifest = storage.read_manifest(out)
    manifest["trained_policies"] = trained
    storage.write_manifest(out, manifest)
    plan.controller, plan.sha256 = policy, trained[key]


def _scheme_tasks(
    scheme: str,
    plans: Sequence[SeedPlan],
    config: Config,
    seed: int,
    backend: Backend | None,
    grid: StateSpaceGrid | None,
) -> list[ChunkTask]:
    """The chunks of one scheme's runs, each policy its own runs, in run order, binning over
    ``grid``'s features if it has one. REVERB's runs are also scored against optimal and energy
    on its own QIs (:func:`default_shadow`), and keep the first :data:`GAP_RUNS` runs'
    trajectories."""
    shadow = default_shadow(scheme)
    record = range(GAP_RUNS) if shadow else (0,)
    tasks = []
    for plan in plans:
        assert plan.controller is not None
        first, stop = plan.runs
        tasks += chunk_tasks(
            scheme,
            plan.controller if backend is None else portable(plan.controller),
            config,
            stop - first,
            seed,
            record,
            first,
            state_space=None if grid is None else grid.features,
            shadow=shadow,
        )
    return tasks


def _run_schemes(
    out: Path,
    schemes: Sequence[str],
    plans: Mapping[str, Sequence[SeedPlan]],
    config: Config,
    seed: int,
    backend: Backend | None,
    progress: bool,
    log: Callable[[str], None],
) -> Iterator[tuple[str, list[Path]]]:
    """Run the schemes' Monte Carlo chunks all at once, so that every worker stays busy, each
    scheme's episodes streamed to its table in run order; as a scheme's last chunk arrives,
    write its trajectories and state-space grid (over all its runs). Yields ``(scheme, the
    paths of the files written)`` in the order of ``schemes``, so that the manifest and every
    table list them in that order whatever the backend."""
    if not schemes:
        return
    plant = make_plant(config.plant.name, config.plant.process_noise_cov)
    results = [MonteCarloResult(s, {}, {}, state_space_grid(s, plant)) for s in schemes]
    jobs = [
        _scheme_tasks(r.scheme, plans[r.scheme], config, seed, backend, r.state_space)
        for r in results
    ]
    left = [len(job) for job in jobs]
    finished: dict[int, list[Path]] = {}
    following = 0
    desc = schemes[0] if len(schemes) == 1 else f"{len(schemes)} schemes"
    with contextlib.ExitStack() as stack:
        tables = [contextlib.ExitStack() for _ in schemes]
        writers = [
            table.enter_context(storage.episode_writer(summaries.episodes_path(out, s)))
            for table, s in zip(tables, schemes, strict=True)
        ]
        for table in tables:  # on an error, the tables not yet closed are discarded
            stack.enter_context(table)
        for j, chunk in stream_jobs(jobs, backend, progress, log, desc):
            writers[j].write(chunk.columns)
            results[j].add(chunk)
            left[j] -= 1
            if left[j] == 0:
                tables[j].close()
                path = summaries.episodes_path(out, schemes[j])
                finished[j] = [path, *_save_extras(out, results[j], config)]
                while following in finished:
                    yield schemes[following], finished.pop(following)
                    following += 1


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


def _planned_parts(
    out: Path, scheme: str, plans: Sequence[SeedPlan], trained: Mapping[str, str]
) -> list[tuple[int | None, tuple[int, int], str | None]]:
    """(seed, runs, policy sha256) of each of this run's policies of ``scheme``; a policy to be
    trained has the sha256 of the one trained here earlier, if still there."""
    return [
        (
            p.seed,
            p.runs,
            p.sha256 if p.sha256 or p.seed is None else _kept_trained(out, scheme, p.seed, trained),
        )
        for p in plans
    ]


def _verified(
    out: Path,
    plans: Mapping[str, Sequence[SeedPlan]],
    previous: Previous,
    trained: Mapping[str, str],
    log: Callable[[str], None],
) -> dict:
    """The finished schemes of the folder's manifest whose data prove them complete and whose
    runs were driven, seed by seed, by the policies this run would use (same seeds, runs and
    policy files)."""
    if previous.manifest is None:
        if previous.problem:
            log(f"rerunning every scheme: {previous.problem}")
        return {}
    done = {}
    for scheme, record in storage.scheme_records(previous.manifest).items():
        if scheme not in plans:
            continue
        problem = summaries.check_scheme_results(out, scheme, record)
        recorded = [(p.seed, p.run_range, p.policy_sha256) for p in record.parts]
        if problem is None and recorded != _planned_parts(out, scheme, plans[scheme], trained):
            problem = "its runs were driven by other policies (training seeds, runs or sha256)"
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
    out, and then the fixed-eta variants of
    :data:`~reverb_twin.core.schemes.ABLATION_SWEEP` it ships policies of (the ablation)."""
    if controller != "shipped":
        return list(REPRODUCE_SCHEMES)
    shipped = [s for s in REPRODUCE_SCHEMES if shipped_seeds(s, plant)]
    left_out = [s for s in REPRODUCE_SCHEMES if s not in shipped]
    if left_out:
        log(
            f"{', '.join(left_out)}: no shipped policy for {plant}; left out (--train, or "
            "--schemes with --policy SCHEME=FILE, runs them)"
        )
    return shipped + [s for s in ABLATION_SWEEP if shipped_seeds(s, plant)]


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
    train_seeds: Sequence[int] | None = None,
) -> Path:
    """Run every scheme, write its episodes, then the summary, the figures and report.md.

    ``schemes`` defaults to :func:`default_schemes`. ``controller`` is how every scheme acts
    (:data:`CONTROLLERS`): with ``shipped`` each scheme's runs are split over its shipped
    training seeds, with ``train`` over the policies trained here with ``train_seeds``
    (default :data:`TRAIN_SEEDS`; :func:`seed_run_ranges`); ``policy_files`` maps a scheme to
    a policy file that drives all its runs instead. ``seed`` is the base seed of the runs'
    random streams. ``command`` is the command line recorded in the manifest and shown in the
    report. The Monte Carlo chunks run
    on ``backend`` (None: in this process; the results are the same on every backend);
    training, if any, runs here.
    """
    config = config or load_config()
    if schemes is None:
        schemes = default_schemes(config.plant.name, controller, log)
    schemes = [check_scheme(s) for s in dict.fromkeys(schemes)]
    how = source_named(controller, allowed=CONTROLLERS)
    if how.kind == "train":
        require_training("reproduce --train")
    policy_files = {check_scheme(s): Path(p) for s, p in (policy_files or {}).items()}
    unused = [s for s in policy_files if s not in schemes]
    if unused:
        raise ConfigError(
            f"--policy {unused[0]}=FILE: scheme {unused[0]!r} is not run (the schemes run: "
            f"{', '.join(schemes)}): add it to --schemes, or drop its policy file"
        )
    train_seeds = check_train_seeds(TRAIN_SEEDS if train_seeds is None else train_seeds)
    check_runs(runs)
    # Every controller that needs no training is built now, so a bad policy file or a
    # controller unfit for the plant is refused before anything is written.
    plans = {s: _plan(s, how, config, policy_files, runs, train_seeds) for s in schemes}
    workers = backend.workers if backend else 1
    check_memory(runs, config, keep_columns=False, workers=workers, shadow=SHADOW_SCHEMES)
    out = Path(out)
    check_disk(out, runs, len(schemes))
    identity = controller_id(controller, policy_files, train_seeds)
    manifest = storage.make_manifest(config, runs, seed, schemes, identity, command=command)
    with open_results(out, REPRODUCE, manifest, OUTPUTS, resume, force, command) as previous:
        trained = previous.manifest.get("trained_policies", {}) if previous.manifest else {}
        done = _verified(out, plans, previous, trained, log)
        if done:
            log(f"resuming in {out}: {', '.join(done)} verified complete")
        manifest["completed"] = {s: r.to_json() for s, r in done.items()}
        manifest["trained_policies"] = trained
        storage.write_manifest(out, manifest)
        started = time.perf_counter()
        pending = [s for s in schemes if s not in done]
        for scheme in pending:
            for plan in plans[scheme]:
                if plan.controller is None:
                    _train_plan(plan, scheme, config, out, trained, log, progress)
        ran = _run_schemes(out, pending, plans, config, seed, backend, progress, log)
        for scheme, files in ran:
            parts = [p.part() for p in plans[scheme]]
            described = "; ".join(dict.fromkeys(p.controller for p in parts))
            manifest = storage.record_scheme(
                out, scheme, files, (0, runs), described, command, parts
            )
        manifest["wall_seconds"] = round(time.perf_counter() - started, 2)
        storage.write_manifest(out, manifest)
        report.write_outputs(out, log)
    return out
