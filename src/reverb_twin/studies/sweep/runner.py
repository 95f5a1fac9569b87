"""The sweep driver: what ``reverb-twin sweep SPEC.toml --out DIR`` runs.

Under the folder's lock, for the whole run, the driver

1. checks the spec and every controller that needs no training before anything is written;
2. applies the rule of every results folder (:mod:`reverb_twin.results.lifecycle`): a folder
   that holds a sweep needs ``resume`` or ``force``, one of another spec ``force``, and one of
   another command is refused; with ``resume`` it keeps the points whose files prove them
   complete (sha256, the identity of their point, rows,
   columns) and the cached policies whose files match;
3. trains every policy that the missing points need and the cache lacks, one task per
   (fingerprint of what the agent sees and learns, scheme, seed); each is written to
   ``policies/`` and recorded as it arrives;
4. evaluates the missing points: the Monte Carlo chunks of every point, scheme and training
   seed (:func:`~reverb_twin.simulation.montecarlo.run_jobs`); a point's file is written, and
   recorded, when its last chunk arrives;
5. combines the point files into ``episodes.parquet`` and ``summary.parquet``.

Two phases, all trainings then all evaluations, keep every worker busy but for the tail of
each. Workers only compute; the driver alone writes, and the manifest is rewritten after every
finished training and point, so a kill -9 of the driver or a worker loses only the work in
flight. Results depend on the tasks alone: the same whatever the backend and worker count, and
whether the sweep ran in one go or was resumed.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from reverb_twin.agents.resolver import PortableController, read_policy, resolve_controller
from reverb_twin.agents.training_extra import require_training
from reverb_twin.agents.transport import PolicyBytes
from reverb_twin.results.formats import SWEEP
from reverb_twin.results.lifecycle import open_results
from reverb_twin.results.sweep_tables import check_point, point_identity
from reverb_twin.simulation.backends import Backend
from reverb_twin.simulation.montecarlo import (
    ChunkTask,
    chunk_tasks,
    joined_columns,
    run_jobs,
)
from reverb_twin.studies.reproduce import check_disk
from reverb_twin.studies.specs import check_spec_memory
from reverb_twin.studies.study_run import StudyRun
from reverb_twin.studies.sweep import cache, manifest, results
from reverb_twin.studies.sweep.spec import (
    SpecError,
    SweepPoint,
    SweepSpec,
    load_spec,
    override_text,
)
from reverb_twin.studies.sweep.tasks import TrainTask, train_policy

FIGURES = "figures"
OUTPUTS = (results.POINTS, cache.POLICIES, FIGURES, results.EPISODES_FILE, results.SUMMARY_FILE)
"""What a sweep writes beside ``sweep.json``: what ``force`` deletes."""


def run_sweep(
    spec: str | Path | SweepSpec, out: str | Path, run: StudyRun | None = None, **options: Any
) -> Path:
    """Run the sweep of ``spec`` (a spec file, or a loaded one) into the folder ``out``.

    ``run`` says where the tasks run and what is kept of the folder (:class:`StudyRun`); its
    fields may also be given as keyword ``options`` (``workers=2``, ``resume=True``, ...). The
    workers import the spec's ``imports`` besides ``run.imports``. Returns ``out``.
    """
    run = StudyRun.of(run, options)
    log = run.log
    spec = spec if isinstance(spec, SweepSpec) else load_spec(spec)
    out = Path(out)
    # Each (point, scheme, training seed) has its runs twice: in its point file and in
    # episodes.parquet.
    tables = 2 * len(spec.points) * len(spec.schemes) * len(spec.train_seeds)
    check_disk(out, spec.runs, tables, "point, scheme and seed tables'")
    check_spec_memory(
        str(spec.path),
        spec.runs,
        len(spec.schemes) * len(spec.train_seeds),  # held until the point's file is written
        ((f"point {p.id}", p.config) for p in spec.points),
        run.workers,
        spec.shadow,
    )
    shipped = _ready_controllers(spec)
    state = manifest.make_manifest(spec, run.command)
    with open_results(out, SWEEP, state, OUTPUTS, run.resume, run.force, run.command) as previous:
        if previous.manifest is not None:
            state["policies"] = previous.manifest["policies"]
            state["completed"] = _verified_points(out, spec, previous.manifest, state, log)
            log(f"resuming in {out}: {len(state['completed'])} of {len(spec.points)} points done")
        elif run.resume:
            why = f" ({previous.problem})" if previous.problem else ""
            log(f"nothing in {out} can be resumed{why}: starting afresh")
        manifest.write_manifest(out, state)
        missing = [p for p in spec.points if str(p.id) not in state["completed"]]
        started = time.perf_counter()
        if missing:
            with contextlib.closing(run.backend_for(spec.imports)) as pool:
                _Driver(out, spec, state, shipped, run.progress, log).run(pool, missing)
        state["wall_seconds"] = round(time.perf_counter() - started, 2)
        manifest.write_manifest(out, state)
        results.combine(out, [p.id for p in spec.points], spec.fields, spec.schemes)
    return out


def _ready_controllers(spec: SweepSpec) -> dict[tuple[str, str], PolicyBytes | None]:
    """Every controller that needs no training, built for every point before any work (a
    policy is loaded once, and checked against each point's config): the policies' bytes by
    (scheme, plant), None for the heuristic. A sweep that trains has none, and needs the train
    extra installed."""
    policies: dict[tuple[str, str], PolicyBytes | None] = {}
    if spec.controller == "train":
        require_training("a sweep with controller = 'train'")
        return policies
    for point in spec.points:
        for scheme in spec.schemes:
            try:
                key = (scheme, point.config.plant.name)
                if key not in policies:
                    policies[key] = read_policy(spec.source, key[1], scheme)
                resolve_controller(spec.source, scheme, point.config, policies[key])
            except ValueError as err:
                raise SpecError(
                    f"{spec.path}: point {point.id} ({override_text(point.overrides)}), "
                    f"controller = {spec.controller!r}: {err}"
                ) from None
    return policies


def _verified_points(
    out: Path, spec: SweepSpec, old: dict, new: dict, log: Callable[[str], None]
) -> dict[str, dict]:
    """The points recorded in ``old`` whose files prove them complete and of this spec's point
    (the identity in ``new``, the manifest of this run); the others are said and rerun."""
    done = {}
    for point in spec.points:
        record = old["completed"].get(str(point.id))
        if not isinstance(record, dict):
            continue
        problem = check_point(out, record, point_identity(new, point.id))
        if problem:
            log(f"rerunning point {point.id}: {problem}")
        else:
            done[str(point.id)] = record
    return done


class _Driver:
    """Hands the tasks of the missing points to a backend and saves what comes back."""

    def __init__(
        self,
        out: Path,
        spec: SweepSpec,
        state: dict,
        shipped: dict[tuple[str, str], PolicyBytes | None],
        progress: bool,
        log: Callable[[str], None],
    ) -> None:
        self.out, self.spec, self.state, self.log = out, spec, state, log
        self.shipped = shipped
        self.progress = progress
        self.fields = spec.field_values()
        self.carried: dict[str, PolicyBytes] = {}  # the trained policies, by fingerprint

    def run(self, pool: Backend, missing: list[SweepPoint]) -> None:
        trainings, policies = self._trainings(missing)
        evaluations = [
            (point, scheme, seed)
            for point in missing
            for scheme in self.spec.schemes
            for seed in self.spec.train_seeds
        ]
        with tqdm(
            total=len(trainings) + len(evaluations),
            desc="sweep",
            unit="task",
            disable=not self.progress,
            dynamic_ncols=True,
            mininterval=1.0,
        ) as bar:
            for i, data in pool.run_unordered(train_policy, trainings):
                policies[trainings[i].fingerprint] = data
                self._save_policy(trainings[i], data)
                bar.update()
            jobs = [
                chunk_tasks(
                    scheme,
                    PortableController(self.spec.source, self._policy(p, scheme, seed, policies)),
                    p.config,
                    self.spec.runs,
                    seed=self.spec.eval_seed,
                    record=(),
                    state_space=None,
                    shadow=self.spec.shadow,
                )
                for p, scheme, seed in evaluations
            ]
            self._evaluate(pool, evaluations, jobs, bar)

    def _policy(
        self, point: SweepPoint, scheme: str, seed: int, trained: dict[str, bytes]
    ) -> PolicyBytes | None:
        """The policy an evaluation acts with (one object per policy, whose digest is taken
        once); None for the heuristic."""
        if self.spec.controller != "train":
            return self.shipped[scheme, point.config.plant.name]
        fp = cache.policy_fingerprint(point.config, scheme, seed)
        if fp not in self.carried:
            self.carried[fp] = PolicyBytes.of(trained[fp], f"the {scheme} policy of seed {seed}")
        return self.carried[fp]

    def _trainings(self, missing: list[SweepPoint]) -> tuple[list[TrainTask], dict[str, bytes]]:
        """The trainings the missing points need, and the cached policies they reuse.

        A policy is trained under the config of the first point of the whole spec that needs
        it, so that it is the same policy whichever points are missing.
        """
        if self.spec.controller != "train":
            return [], {}
        needed: dict[str, TrainTask] = {}
        for point in self.spec.points:
            for scheme in self.spec.schemes:
                for seed in self.spec.train_seeds:
                    fp = cache.policy_fingerprint(point.config, scheme, seed)
                    needed.setdefault(fp, TrainTask(fp, scheme, seed, point.config))
        wanted = {
            cache.policy_fingerprint(point.config, scheme, seed)
            for point in missing
            for scheme in self.spec.schemes
            for seed in self.spec.train_seeds
        }
        trainings, policies = [], {}
        for fp, task in needed.items():
            if fp not in wanted:
                continue
            data = cache.cached_policy(self.out, fp, self.state["policies"], self.log)
            if data is None:
                trainings.append(task)
            else:
                policies[fp] = data
        return trainings, policies

    def _save_policy(self, task: TrainTask, data: bytes) -> None:
        record = cache.store_policy(self.out, task.fingerprint, data, task.scheme, task.seed)
        self.state["policies"][task.fingerprint] = record
        manifest.write_manifest(self.out, self.state)

    def _evaluate(
        self,
        pool: Backend,
        evaluations: list[tuple[SweepPoint, str, int]],
        jobs: list[list[ChunkTask]],
        bar: tqdm,
    ) -> None:
        """Run the evaluations (a job of chunks each); write each point's file when its last
        evaluation arrives."""
        left: dict[int, int] = {}
        for point, _, _ in evaluations:
            left[point.id] = left.get(point.id, 0) + 1
        arrived: dict[int, dict[int, dict[str, np.ndarray]]] = {p: {} for p in left}
        for i, chunks in run_jobs(jobs, pool):
            point = evaluations[i][0].id
            arrived[point][i] = joined_columns(chunks)
            bar.update()
            if len(arrived[point]) == left[point]:
                done = arrived.pop(point)
                parts = [(evaluations[j][2], done[j]) for j in sorted(done)]
                table = results.point_table(
                    point, self.fields, parts, self.spec.features, self.spec.shadow
                )
                self.state["completed"][str(point)] = results.write_point(
                    self.out, point, table, point_identity(self.state, point)
                )
                manifest.write_manifest(self.out, self.state)
