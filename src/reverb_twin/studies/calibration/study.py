"""The calibration's Optuna study, kept in ``DIR/study.journal``.

The journal (``optuna.storages.JournalStorage`` on a ``JournalFileBackend``) records every
trial as it is asked and told, so a killed calibration loses only the trials in flight and
``--resume`` continues the same study. The study records the spec it searches for
(:meth:`CalibrationSpec.identity`), as the folder's manifest does; a journal of another spec's
study is refused. Only the driver opens the journal; workers evaluate and return.

A trial is *counted* when it is complete, or failed with a recorded ``error`` (its config was
refused, or its runs gave a non-finite number): either way it was tried. A trial left running
by a killed calibration is marked failed, without an error, on resume; it is not counted, and
its place is taken by a new trial.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import optuna
from optuna.storages import JournalStorage
from optuna.storages.journal import JournalFileBackend
from optuna.trial import FrozenTrial, TrialState

from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.formats import CALIBRATE
from reverb_twin.results.manifest import compare, conflict_error
from reverb_twin.studies.calibration import objective
from reverb_twin.studies.calibration.spec import CalibrationSpec

JOURNAL = "study.journal"
STUDY_NAME = "calibration"
SPEC_ATTR = "spec"
ERROR_ATTR = "error"


@contextlib.contextmanager
def quiet_optuna() -> Iterator[None]:
    """Optuna's info logging and its experimental warnings off for the block, then restored."""
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            yield
    finally:
        optuna.logging.set_verbosity(verbosity)


def journal_path(folder: Path) -> Path:
    """The Optuna journal file of a calibration folder (``--resume`` reads it)."""
    return folder / JOURNAL


def open_storage(folder: Path) -> JournalStorage:
    """The journal storage of ``folder`` (created if missing)."""
    path = journal_path(folder)
    try:
        return JournalStorage(JournalFileBackend(str(path)))
    except Exception as err:  # optuna replays the log: any damage surfaces here
        raise ResultsDamagedError(f"{path} cannot be read as an Optuna journal ({err})") from None


def prepare_study(folder: Path, spec: CalibrationSpec, log) -> JournalStorage:
    """The storage holding this spec's study, ready for new trials.

    The folder has passed the rule of every results folder (:mod:`reverb_twin.results.lifecycle`),
    so a journal still in it is one to resume: it must hold the study of this spec (the spec it
    records is compared as the manifest's is); its stale trials are marked failed. Without a
    journal, a new study.
    """
    path = journal_path(folder)
    had_journal = path.exists() and path.stat().st_size > 0
    storage = open_storage(folder)
    try:
        names = [s.study_name for s in storage.get_all_studies()]
        if STUDY_NAME not in names and had_journal:
            # Nothing readable in a non-empty journal: never append to it.
            raise ValueError("it holds no readable study")
        if STUDY_NAME not in names:
            study = optuna.create_study(
                storage=storage, study_name=STUDY_NAME, direction="minimize"
            )
            study.set_user_attr(SPEC_ATTR, spec.identity())
            return storage
        study = optuna.load_study(study_name=STUDY_NAME, storage=storage)
    except Exception as err:  # optuna asserts on a log it cannot replay
        raise ResultsDamagedError(
            f"{path} cannot be read as an Optuna journal ({type(err).__name__}: {err}); pass "
            "--force to start afresh"
        ) from None
    recorded = study.user_attrs.get(SPEC_ATTR)
    if not isinstance(recorded, dict):
        raise conflict_error(folder, CALIBRATE, ["the study records no spec"])
    differ = compare(CALIBRATE, recorded, spec.identity())
    if differ:
        raise conflict_error(folder, CALIBRATE, differ)
    check_losses(path, study.trials, spec)
    done = len(counted(study.trials))
    stale = [t for t in study.trials if t.state == TrialState.RUNNING]
    study_id = storage.get_study_id_from_name(STUDY_NAME)
    for trial in stale:
        trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, trial.number)
        storage.set_trial_state_values(trial_id, TrialState.FAIL)
    log(
        f"resuming in {folder}: {done} of {spec.trials} trials done"
        + (f"; {len(stale)} interrupted trials marked failed" if stale else "")
    )
    return storage


def check_losses(path: Path, trials: list[FrozenTrial], spec: CalibrationSpec) -> None:
    """ResultsDamagedError naming the journal and the trial unless each complete trial's loss
    is the loss of its recorded figures, sum_i weight_i * log(figure_i / value_i)^2
    (:func:`.objective.loss`): a loss edited on disk would be the reported best."""
    for trial in trials:
        if trial.state != TrialState.COMPLETE:
            continue
        figures = trial.user_attrs.get("figures")
        try:
            measured = [float(figures[t.label]) for t in spec.targets]
        except (KeyError, TypeError, ValueError):
            measured = None
        expected = objective.loss(spec.targets, measured) if measured else math.nan
        if not math.isclose(trial.value, expected, rel_tol=1e-9, abs_tol=1e-12):
            raise ResultsDamagedError(
                f"{path}: trial {trial.number}'s loss {trial.value!r} is not the loss of its "
                f"recorded figures ({expected!r}); pass --force to start afresh"
            )


def counted(trials: list[FrozenTrial]) -> list[FrozenTrial]:
    """The trials that count towards the requested number (module doc)."""
    return [
        t
        for t in trials
        if t.state == TrialState.COMPLETE
        or (t.state == TrialState.FAIL and ERROR_ATTR in t.user_attrs)
    ]


def sampler(spec: CalibrationSpec, asked: int) -> optuna.samplers.TPESampler:
    """The TPE sampler for the next trials of a study that has ``asked`` trials so far.

    Its seed is derived from ``sampler_seed`` and ``asked``: a resumed study goes on with fresh
    draws (a sampler seeded as at the start would propose the first trials again), and a study
    run in one go or resumed at the same point asks the same trials.
    """
    seed = int(np.random.SeedSequence(spec.sampler_seed, spawn_key=(asked,)).generate_state(1)[0])
    return optuna.samplers.TPESampler(
        seed=seed, n_startup_trials=spec.startup_trials, multivariate=True, constant_liar=True
    )


def load(storage: JournalStorage, spec: CalibrationSpec) -> optuna.Study:
    """The study, with the sampler for its next trials."""
    asked = len(storage.get_all_trials(storage.get_study_id_from_name(STUDY_NAME), deepcopy=False))
    return optuna.load_study(study_name=STUDY_NAME, storage=storage, sampler=sampler(spec, asked))
