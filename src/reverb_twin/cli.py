"""The ``reverb-twin`` command line: reproduce | sweep | calibrate | plot | train | evaluate |
power | config."""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import os
import shlex
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from reverb_twin.core.config.checks import (
    COUNT,
    LEGACY_SEED,
    NON_NEGATIVE,
    SEED,
    ConfigError,
    Range,
    check_choice,
    check_integer,
    check_number,
)
from reverb_twin.core.config.schema import DISTANCE, Config
from reverb_twin.core.loading import load_config, parse_override
from reverb_twin.core.schemes import REPRODUCE_SCHEMES, SCHEME_REGISTRY
from reverb_twin.core.validation import check_scheme_name
from reverb_twin.plugins import load_plugins
from reverb_twin.results.lock import folder_lock
from reverb_twin.simulation.backends import Backend, WorkerLostError

if TYPE_CHECKING:  # the agents (torch) load only for the commands that need them
    from reverb_twin.agents.base import Controller
    from reverb_twin.studies.study_run import StudyRun

T = TypeVar("T")


def _config_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config",
        dest="configs",
        action="append",
        type=Path,
        default=[],
        help="TOML config file, layered on the plant's default config; repeat it to layer a "
        "scenario and then your own file (default: the paper's set-up)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override one config field, e.g. --set twin.max_sensors=5",
    )


def _backend_arguments(parser: argparse.ArgumentParser) -> None:
    from reverb_twin.simulation.backends import BACKENDS

    parser.add_argument(
        "--backend",
        type=_argument(lambda text: check_choice("--backend", text, BACKENDS)),
        choices=BACKENDS,  # for the help; the type refuses another name first
        default="local",
        help="where the work runs: local processes, or a Dask cluster (default: local)",
    )
    parser.add_argument(
        "--workers",
        type=_integer("--workers"),
        default=None,
        help="worker processes (default: one per CPU; local with 1 runs in this process)",
    )
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="address of a running Dask scheduler, e.g. tcp://10.0.0.1:8786 (--backend dask; "
        "default: start a LocalCluster)",
    )


def _backend(args: argparse.Namespace):  # -> Backend, imported lazily (Dask is optional)
    from reverb_twin.simulation.backends import make_backend

    return make_backend(args.backend, args.workers, args.scheduler, args.modules)


POOL_RUNS = 1000
"""Runs in all from which a local job starts a pool of workers: below, their start-up (about a
second) costs more than it saves."""


@contextlib.contextmanager
def _monte_carlo_backend(
    args: argparse.Namespace, runs: int, chunks: int
) -> Iterator[Backend | None]:
    """The backend of a Monte Carlo job of ``runs`` runs in all, in ``chunks`` chunks, closed at
    the end; None (this process, torch settings untouched) for a local job of one worker or of
    one chunk, or one under :data:`POOL_RUNS` runs whose workers were not asked for, where a
    pool would only add its start-up. The results are the same on every backend."""
    small = args.workers is None and runs < POOL_RUNS
    if args.backend == "local" and (args.workers == 1 or chunks == 1 or small):
        yield None
        return
    backend = _backend(args)
    try:
        yield backend
    finally:
        backend.close()


def _load(args: argparse.Namespace) -> Config:
    return load_config(args.configs, dict(parse_override(o) for o in args.overrides))


# --- argument types: each value goes through the one checker, as a config field does ----------
SCHEME_OF_YOUR_OWN = "a scheme of your own: --import MODULE"


def _argument(check: Callable[[str], T]) -> Callable[[str], T]:
    """An argparse type: ``check(text)``, whose :class:`ConfigError` (naming the option, the
    value and what is allowed) becomes argparse's error in the checker's own words."""

    def parse(text: str) -> T:
        try:
            return check(text)
        except ConfigError as err:
            # An ArgumentError of no argument: argparse prints the usage, then the message as
            # is (it names the option already), and exits with 2.
            raise argparse.ArgumentError(None, str(err)) from None

    return parse


def _read(text: str) -> Any:
    """``text`` as an int or a float, else the text, which the checker refuses by its type."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _study_arguments(
    parser: argparse.ArgumentParser,
    spec: str,
    resume: str,
    force: str,
    options: Mapping[str, Mapping[str, Any]] | None = None,
) -> None:
    """A study command's arguments (sweep, calibrate): its spec file, --out, the command's own
    ``options`` (flag: add_argument's keywords), --resume, --force, --quiet and the back-end;
    ``spec``, ``resume`` and ``force`` are their help."""
    parser.add_argument("spec", type=Path, help=spec)
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    for flag, keywords in (options or {}).items():
        parser.add_argument(flag, **keywords)
    parser.add_argument("--resume", action="store_true", help=resume)
    parser.add_argument("--force", action="store_true", help=force)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    _backend_arguments(parser)


def _integer(option: str, allowed: Range = COUNT) -> Callable[[str], int]:
    return _argument(lambda text: check_integer(option, _read(text), allowed))


def _number(option: str, allowed: Range) -> Callable[[str], float]:
    return _argument(lambda text: check_number(option, _read(text), allowed))


def _scheme(option: str) -> Callable[[str], str]:
    return _argument(lambda text: check_scheme_name(option, text, SCHEME_OF_YOUR_OWN))


def _policy_path(text: str) -> str | Path:
    if text == "heuristic":
        return text
    if not text.strip():
        raise ConfigError("--policy is empty: give a policy file, or 'heuristic'")
    return Path(text)


def _scheme_policy(text: str) -> tuple[str, Path]:
    scheme, sep, path = text.partition("=")
    if not sep or not path.strip():
        raise ConfigError(f"--policy {text!r} must look like SCHEME=FILE")
    return check_scheme_name("--policy SCHEME", scheme, SCHEME_OF_YOUR_OWN), Path(path)


# --- commands ---------------------------------------------------------------------------------
def cmd_reproduce(args: argparse.Namespace) -> int:
    """``reverb-twin reproduce``: the paper's Section V into ``--out``; returns the exit code."""
    from reverb_twin.studies.reproduce import reproduce

    controller = "train" if args.train else ("heuristic" if args.heuristic else "shipped")
    config = _load(args)
    # A chunk per scheme and seed at least, all run at once: the schemes asked for, or the
    # paper's five, optimal and energy at least.
    schemes = len(args.schemes or REPRODUCE_SCHEMES)
    with _monte_carlo_backend(args, args.runs * schemes, schemes) as backend:
        reproduce(
            out=args.out,
            runs=args.runs,
            schemes=args.schemes,
            seed=args.seed,
            controller=controller,
            resume=args.resume,
            force=args.force,
            config=config,
            progress=not args.quiet,
            command=args.command_line,
            policy_files=dict(args.policies),
            backend=backend,
            train_seeds=args.train_seeds,
        )
    print(f"report: {Path(args.out) / 'report.md'}")
    return 0


def _study_run(args: argparse.Namespace) -> StudyRun:
    """How a sweep or a calibration runs, from the command line: the backend, resuming or
    starting afresh, progress, the command and the plugin modules."""
    from reverb_twin.studies.study_run import StudyRun

    same_names = ("backend", "workers", "scheduler", "resume", "force")  # option = field
    return StudyRun(
        **{name: getattr(args, name) for name in same_names},
        progress=not args.quiet,
        command=args.command_line,
        imports=args.modules,
    )


def cmd_sweep(args: argparse.Namespace) -> int:
    """``reverb-twin sweep``: run a sweep spec into ``--out``; returns the exit code."""
    from reverb_twin.studies.sweep import run_sweep
    from reverb_twin.studies.sweep.results import EPISODES_FILE, SUMMARY_FILE

    out = run_sweep(args.spec, args.out, _study_run(args))
    print(f"summary: {out / SUMMARY_FILE} (a row per point, scheme and metric)")
    print(f"episodes: {out / EPISODES_FILE} (a row per point, scheme, seed and run)")
    print(f"read them with pandas: pd.read_parquet({str(out / SUMMARY_FILE)!r})")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """``reverb-twin calibrate``: an Optuna fit of config fields; returns the exit code."""
    if importlib.util.find_spec("optuna") is None:
        raise ValueError(
            "reverb-twin calibrate needs Optuna: pip install 'reverb-twin[optuna]' "
            "(with -c constraints.txt)"
        )
    from reverb_twin.studies.calibration import run_calibration
    from reverb_twin.studies.calibration.outputs import CALIBRATION_JSON, REPORT_FILE

    out = run_calibration(args.spec, args.out, args.trials, _study_run(args))
    print(f"fitted: {out / CALIBRATION_JSON}")
    print(f"report: {out / REPORT_FILE}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """Rewrite a results folder's summary, figures and report.md, or a sweep's figures."""
    from reverb_twin.reporting import report
    from reverb_twin.results.formats import CALIBRATE, REPRODUCE, SWEEP
    from reverb_twin.results.manifest import read_manifest

    if (args.results / SWEEP.file).is_file():
        return _plot_sweep(args)
    if (args.results / CALIBRATE.file).is_file():
        raise ValueError(
            f"{args.results} holds calibrate results: plot draws reproduce and sweep folders "
            "(calibrate draws its own figures)"
        )
    read_manifest(args.results, REPRODUCE)  # a clear error for a folder that holds no results
    with folder_lock(args.results, args.command_line):
        for path in report.write_outputs(args.results, log=print):
            print(f"wrote {path}")
    return 0


def _plot_sweep(args: argparse.Namespace) -> int:
    from reverb_twin.reporting.sweep_figures import draw_sweep_figures
    from reverb_twin.results.formats import SWEEP
    from reverb_twin.results.manifest import read_manifest

    read_manifest(args.results, SWEEP)  # a clear error for a damaged sweep.json
    notes: list[str] = []
    with folder_lock(args.results, args.command_line):
        for path in draw_sweep_figures(args.results, notes):
            print(f"wrote {path}")
    for note in notes:
        print(note)
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    """``reverb-twin train``: train one scheme's PPO agent into ``--out``; returns the exit code."""
    from reverb_twin.agents.training_extra import require_training

    require_training("reverb-twin train")
    config = _load(args)
    with folder_lock(args.out, args.command_line):
        return _train_into(args, config)


def _train_into(args: argparse.Namespace, config: Config) -> int:
    from reverb_twin.agents.ppo import train
    from reverb_twin.agents.selection import selection_lines

    policy = train(
        args.scheme,
        config,
        seed=args.seed,
        total_timesteps=args.timesteps,
        out_dir=args.out,
        checkpoint_every=args.checkpoint_every,
        tensorboard=args.tensorboard,
        csv_log=args.csv,
        progress=not args.quiet,
    )
    path = policy.save(args.out / f"{args.scheme}.zip")
    print(
        f"saved {path} ({policy.meta['total_timesteps']} timesteps, "
        f"{policy.meta['train_seconds']:.1f} s)"
    )
    for line in selection_lines(policy.meta.get("selection")):
        print(line)
    if args.eval_episodes:
        _print_evaluation(args, policy, config, args.eval_episodes, args.eval_seed)
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """``reverb-twin evaluate``: one controller over Monte Carlo episodes; returns the exit code."""
    from reverb_twin.agents.resolver import resolve_controller, source_named

    config = _load(args)
    if args.policy is None:
        source = source_named("shipped")
    elif args.policy == "heuristic":
        source = source_named("heuristic")
    else:
        source = source_named("file", args.policy)
    controller = resolve_controller(source, args.scheme, config)
    from reverb_twin.simulation.montecarlo import chunk_count

    chunks = chunk_count(args.episodes)
    with _monte_carlo_backend(args, args.episodes, chunks) as backend:
        _print_evaluation(args, controller, config, args.episodes, args.seed, backend)
    return 0


def _print_evaluation(
    args: argparse.Namespace,
    controller: Controller,
    config: Config,
    episodes: int,
    seed: int,
    backend: Backend | None = None,
) -> None:
    """The table of ``args.scheme`` that evaluate prints, and train after --eval-episodes."""
    from reverb_twin.studies.evaluation import print_evaluation

    print_evaluation(
        args.scheme, controller, config, episodes, seed, progress=not args.quiet, backend=backend
    )


def cmd_power(args: argparse.Namespace) -> int:
    """``reverb-twin power``: Lemma 1's power (eq. power_require), exact and Azari, per distance."""
    from reverb_twin.core.radio.channel import required_power

    channel = _load(args).channel
    print(
        f"Lemma 1 transmit power (G = {channel.rician_factor_db} dB, "
        f"eps = {channel.outage_probability:g}, alpha = {channel.path_loss_exponent})"
    )
    print(f"{'distance [m]':>12}  {'exact [mW]':>11}  {'azari [mW]':>11}  {'azari/exact':>11}")
    for d in args.distances:
        exact = float(required_power(d, channel, "exact"))
        try:
            azari = float(required_power(d, channel, "azari"))
            print(f"{d:>12g}  {exact * 1e3:>11.4f}  {azari * 1e3:>11.4f}  {azari / exact:>11.5f}")
        except ValueError as err:
            print(f"{d:>12g}  {exact * 1e3:>11.4f}  {'n/a':>11}  ({err})")
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    """``reverb-twin config``: print the resolved configuration as JSON."""
    print(json.dumps(_load(args).to_dict(), indent=2))
    return 0


# --- parser -----------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The ``reverb-twin`` argument parser: every subcommand and option, with its help."""
    parser = argparse.ArgumentParser(
        prog="reverb-twin",
        description="REVERB: a digital twin that controls a plant with PPO and schedules "
        "wireless sensors by value of information.",
    )
    parser.add_argument(
        "--import",
        dest="modules",
        action="append",
        default=[],
        metavar="MODULE",
        help="import a module that registers schemes or plants of its own (repeatable; "
        "accepted anywhere on the line)",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("reproduce", help="reproduce the paper's Section V (figures, table, report)")
    p.add_argument(
        "--runs", type=_integer("--runs"), default=1000, help="Monte Carlo runs per scheme"
    )
    p.add_argument(
        "--schemes",
        nargs="+",
        type=_scheme("--schemes"),
        default=None,
        help=f"schemes to run (default: {' '.join(REPRODUCE_SCHEMES)}; with the shipped "
        "policies, those shipped for the plant)",
    )
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder")
    p.add_argument(
        "--seed",
        type=_integer("--seed", SEED),
        default=0,
        help="base seed; run r uses (seed, r)",
    )
    how = p.add_mutually_exclusive_group()
    how.add_argument(
        "--train",
        action="store_true",
        help="train every scheme from scratch first, once per --train-seeds seed",
    )
    p.add_argument(
        "--train-seeds",
        nargs="+",
        type=_integer("--train-seeds", LEGACY_SEED),
        default=None,
        metavar="SEED",
        help="with --train, the training seeds of each scheme; the runs are split over them "
        "(default: 0 1 2 3 4, reverb_twin.studies.reproduce.TRAIN_SEEDS)",
    )
    how.add_argument(
        "--heuristic",
        action="store_true",
        help="use the energy-pumping heuristic instead of PPO policies",
    )
    p.add_argument(
        "--policy",
        dest="policies",
        action="append",
        type=_argument(_scheme_policy),
        default=[],
        metavar="SCHEME=FILE",
        help="evaluate SCHEME with this policy file (repeatable)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the schemes whose results are verified complete, run the rest",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the results of an earlier reproduce in the folder (another command's "
        "folder is always refused)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    _config_arguments(p)
    _backend_arguments(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser(
        "sweep", help="run a scenario sweep: each point's schemes trained once, then evaluated"
    )
    _study_arguments(
        p,
        spec="the sweep's spec (TOML): base, schemes, seeds, runs, eval_seed, controller, "
        "imports, [set], [grid], [[points]]",
        resume="keep the points verified complete and the cached policies, run the rest",
        force="replace the sweep already in the folder",
    )
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "calibrate",
        help="fit config fields to the paper's baseline figures (an Optuna search)",
    )
    _study_arguments(
        p,
        spec="the calibration's spec (TOML): base, [set], [parameters.*], [[targets]], "
        "controller, runs, eval_seed, trials, sampler_seed",
        resume="continue the study in OUT/study.journal up to --trials; finished trials are kept",
        force="start afresh in a folder that holds a study",
        options={
            "--trials": {
                "type": _integer("--trials"),
                "default": None,
                "help": "trials to reach in the study (default: the spec's trials)",
            }
        },
    )
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser(
        "plot",
        help="rewrite a results folder's summary, figures and report.md (a sweep's figures) "
        "from its saved episodes; nothing is simulated",
        description="Rewrite, from the saved and verified episodes, what reproduce wrote after "
        "its runs: summary.csv, summary.json, every figure with data and report.md; for a sweep "
        "folder, the sweep's figures. Nothing is simulated.",
    )
    p.add_argument(
        "results", type=Path, help="a results folder written by reproduce, or a sweep folder"
    )
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("train", help="train the PPO agent of one scheme")
    p.add_argument(
        "--scheme", type=_scheme("--scheme"), required=True, help="the scheme whose agent trains"
    )
    p.add_argument(
        "--timesteps",
        type=_integer("--timesteps"),
        default=None,
        help="training timesteps (default: ppo.total_timesteps of the config)",
    )
    p.add_argument(
        "--seed", type=_integer("--seed", LEGACY_SEED), default=0, help="training seed (default: 0)"
    )
    p.add_argument("--out", type=Path, default=Path("policies"), help="folder for the policy")
    p.add_argument(
        "--checkpoint-every",
        type=_integer("--checkpoint-every"),
        default=None,
        metavar="STEPS",
        help="write a checkpoint policy file every STEPS timesteps (default: none)",
    )
    p.add_argument("--tensorboard", action="store_true", help="TensorBoard logs in OUT/logs")
    p.add_argument("--csv", action="store_true", help="CSV training logs in OUT/logs")
    p.add_argument(
        "--eval-episodes",
        type=_integer("--eval-episodes", NON_NEGATIVE),
        default=200,
        help="evaluation episodes after training (0: none)",
    )
    p.add_argument(
        "--eval-seed",
        type=_integer("--eval-seed", SEED),
        default=1000,
        help="base seed of the evaluation episodes (default: 1000)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _config_arguments(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "evaluate",
        help="evaluate a controller (a policy file, the shipped policy or the heuristic) over "
        "Monte Carlo episodes",
    )
    p.add_argument(
        "--scheme", type=_scheme("--scheme"), required=True, help="the scheme to evaluate"
    )
    p.add_argument(
        "--episodes",
        type=_integer("--episodes"),
        default=200,
        help="Monte Carlo episodes (default: 200)",
    )
    p.add_argument(
        "--policy",
        type=_argument(_policy_path),
        default=None,
        help="policy file, or 'heuristic' (default: the shipped policy)",
    )
    p.add_argument(
        "--seed",
        type=_integer("--seed", SEED),
        default=1000,
        help="base seed; episode r uses (seed, r) (default: 1000)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _config_arguments(p)
    _backend_arguments(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("power", help="print Lemma 1's transmit power, exact and Azari")
    p.add_argument(
        "--distances",
        type=_number("--distances", DISTANCE),
        nargs="+",
        default=[1.0, 10.0, 20.0],
        metavar="METRES",
        help="SA-to-AP distances [m] to print the power for (default: 1 10 20)",
    )
    _config_arguments(p)
    p.set_defaults(func=cmd_power)

    p = sub.add_parser("config", help="print the resolved configuration")
    _config_arguments(p)
    p.set_defaults(func=cmd_config)
    return parser


def _import_plugins(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Import the plugins before the real parse, which checks scheme names against the registry
    they add to; returns argv without the ``--import`` options, and the modules imported (for
    worker processes to import in turn). The schedulers they register are guarded, so that one
    that raises inside a run is an error naming its scheme, not a traceback."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--import", dest="modules", action="append", default=[])
    known, rest = pre.parse_known_args(argv)
    load_plugins(known.modules, SCHEME_REGISTRY)
    return rest, known.modules


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``); returns the exit code (2 for a
    user error, printed as one line on stderr).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        rest, modules = _import_plugins(argv)
    except ValueError as err:
        print(f"reverb-twin: error: {err}", file=sys.stderr)
        return 2
    args = build_parser().parse_args(rest)
    args.modules = modules
    args.command_line = shlex.join(["reverb-twin", *argv])

    try:
        return args.func(args)
    except BrokenPipeError:
        # The reader went away (`reverb-twin config | head`): nothing more to say to it.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except ValueError as err:  # ConfigError, PolicyError, ResultsDamagedError, ... included
        print(f"reverb-twin: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a path that cannot be read or written: name it
        where = f"{err.filename}: " if err.filename else ""
        print(f"reverb-twin: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except WorkerLostError as err:
        print(f"reverb-twin: error: {err}; rerun with --resume to continue", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "reverb-twin: interrupted; finished work is saved (rerun the command with --resume "
            "to continue)",
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
