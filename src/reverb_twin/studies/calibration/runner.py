"""The calibration driver: what ``reverb-twin calibrate SPEC.toml --out DIR`` runs.

Under the folder's lock, the driver

1. checks the spec (and the controller of every scheme it needs) before anything is written;
2. applies the rule of every results folder (:mod:`reverb_twin.results.lifecycle`): a folder
   that holds a calibration needs ``resume`` or ``force``, one of another spec ``force``, and
   one of another command is refused; on resume, checks the journal against the seal the
   manifest records (:mod:`.journal`) and each trial's loss against its figures; then opens
   the study in ``DIR/study.journal`` (:mod:`.study`), new or resumed, and records the spec
   and the journal's seal in ``calibration-manifest.json``;
3. asks Optuna's TPE sampler for trials, as many at once as there are workers, and hands each
   trial's schemes to the backend as tasks (:mod:`.scoring`); a trial is told to the study,
   with its figures, as its last task arrives, and the journal sealed again, so a killed
   calibration loses only the trials in flight; this goes on until the study holds the
   requested number of counted trials;
4. scans each parameter at the best point (:mod:`.sensitivity`);
5. writes ``calibration.json``, ``trials.parquet``, ``sensitivity.parquet``,
   ``elasticities.parquet``, the figures and ``report.md`` (:mod:`.outputs`).

Only the driver touches the journal and the files; workers evaluate. Trials are asked in
batches of the worker count, so a search is reproducible for a given sampler seed and worker
count, whatever the timing of the workers.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import optuna
from tqdm.auto import tqdm

from reverb_twin.agents.transport import PolicyBytes
from reverb_twin.results.formats import CALIBRATE
from reverb_twin.results.lifecycle import open_results
from reverb_twin.results.manifest import write_manifest
from reverb_twin.simulation.backends import Backend
from reverb_twin.studies.calibration import journal, outputs, sensitivity, study
from reverb_twin.studies.calibration.scoring import ConfigScore, config_or_error, score_configs
from reverb_twin.studies.calibration.spec import CalibrationSpec, Parameter, load_calibration_spec
from reverb_twin.studies.specs import check_spec_memory
from reverb_twin.studies.study_run import StudyRun


def run_calibration(
    spec: str | Path | CalibrationSpec,
    out: str | Path,
    trials: int | None = None,
    run: StudyRun | None = None,
    **options: Any,
) -> Path:
    """Calibrate ``spec`` (a spec file, or a loaded one) into the folder ``out``, to ``trials``
    counted trials (default: the spec's). ``run`` says where the trials run and what is kept of
    the folder (:class:`~reverb_twin.studies.study_run.StudyRun`); its fields may also be given
    as keyword ``options``. Returns ``out``."""
    run = StudyRun.of(run, options)
    spec = spec if isinstance(spec, CalibrationSpec) else load_calibration_spec(spec)
    if trials is not None:
        spec = replace(spec, trials=trials)
    policy = spec.controller_bytes()
    # A trial's schemes are held together; the base config's network stands for the trials'.
    trial = [("a trial (base config)", spec.base_config)]
    check_spec_memory(str(spec.path), spec.runs, len(spec.schemes), trial, run.workers)
    out = Path(out)
    started = time.perf_counter()
    record = outputs.make_manifest(spec, run.command)
    with (
        open_results(
            out, CALIBRATE, record, outputs.OUTPUTS, run.resume, run.force, run.command
        ) as previous,
        study.quiet_optuna(),
    ):
        path = study.journal_path(out)
        if previous.manifest is not None:  # resuming: the journal must be the one sealed
            journal.verify(path, previous.manifest.get(journal.SEAL), run.log)
        storage = study.prepare_study(out, spec, run.log)

        def seal() -> None:
            write_manifest(out, CALIBRATE, {**record, journal.SEAL: journal.seal(path)})

        seal()
        with contextlib.closing(run.backend_for()) as pool:
            _search(storage, spec, pool, policy, run.progress, seal)
            found = study.load(storage, spec)
            best = _best(found)
            probes = sensitivity.plan(spec, best)
            if probes:
                run.log(f"sensitivity: {len(probes)} evaluations at the best point")
            configs = [config_or_error(spec, {**best, p.parameter: p.value}) for p in probes]
            scanned = score_configs(spec, configs, pool, policy)
        outputs.write_all(
            out,
            spec,
            found.trials,
            best,
            probes,
            scanned,
            time.perf_counter() - started,
            run.command,
        )
    return out


def _search(
    storage: optuna.storages.JournalStorage,
    spec: CalibrationSpec,
    pool: Backend,
    policy: PolicyBytes | None,
    progress: bool,
    seal: Callable[[], None],
) -> None:
    """Ask, evaluate and tell trials until the study has ``spec.trials`` counted ones, sealing
    the journal in the manifest as each is told."""
    done = len(study.counted(study.load(storage, spec).trials))
    with tqdm(
        total=spec.trials,
        initial=min(done, spec.trials),
        desc="calibrate",
        unit="trial",
        disable=not progress,
        dynamic_ncols=True,
        mininterval=1.0,
    ) as bar:
        while done < spec.trials:
            current = study.load(storage, spec)
            asked = [current.ask() for _ in range(min(spec.trials - done, pool.workers))]
            values = [{p.name: _suggest(trial, p) for p in spec.parameters} for trial in asked]
            configs = [config_or_error(spec, v) for v in values]

            def tell(i: int, evaluation: ConfigScore, batch=asked, study_=current) -> None:
                _tell(study_, batch[i], evaluation)
                seal()
                bar.update()

            score_configs(spec, configs, pool, policy, tell)
            done += len(asked)


def _suggest(trial: optuna.Trial, parameter: Parameter) -> float:
    if parameter.integer:
        return trial.suggest_int(parameter.name, int(parameter.low), int(parameter.high))
    return trial.suggest_float(parameter.name, parameter.low, parameter.high, log=parameter.log)


def _tell(found: optuna.Study, trial: optuna.Trial, evaluation: ConfigScore) -> None:
    """Record a trial's figures, means and timing, then its loss (or its failure)."""
    trial.set_user_attr("figures", evaluation.figures)
    trial.set_user_attr("means", evaluation.means)
    trial.set_user_attr("seconds", round(evaluation.seconds, 3))
    trial.set_user_attr("pids", evaluation.pids)
    if evaluation.error is not None:
        trial.set_user_attr(study.ERROR_ATTR, evaluation.error)
        found.tell(trial, state=optuna.trial.TrialState.FAIL)
    else:
        found.tell(trial, evaluation.loss)


def _best(found: optuna.Study) -> dict[str, float]:
    """The parameters of the trial of least loss; a clear error when no trial completed."""
    complete = found.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if not complete:
        errors = [t.user_attrs.get(study.ERROR_ATTR) for t in found.trials]
        first = next((e for e in errors if e), "none recorded")
        raise ValueError(f"no calibration trial completed; the first error: {first}")
    return dict(found.best_trial.params)
