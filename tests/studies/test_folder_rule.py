"""One rule for the folders of `reproduce`, `sweep` and `calibrate`, on the command line: a
folder that holds results is refused without --resume or --force (exit 2, one line naming the
folder and both flags), another command's folder is refused even with --force and left as it
was, --force replaces the command's own results, and --resume keeps what verifies.

Tiny runs throughout: the heuristic controller and a few short episodes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import optuna
import pytest

from reverb_twin.cli import main
from reverb_twin.results.lock import LOCK_FILE
from reverb_twin.results.storage import read_manifest, scheme_records
from reverb_twin.studies.calibration.study import STUDY_NAME, open_storage
from tiny_specs import SWEEP_SPEC, calibration_spec

pytestmark = pytest.mark.slow  # reproduce, sweep and calibrate (Optuna) runs, three of each

CALIBRATION_SPEC = calibration_spec(trials=1)


def _reproduce(out: Path, *extra: str) -> list[str]:
    args = ["reproduce", "--runs", "3", "--seed", "1", "--heuristic", "--quiet"]
    return [*args, "--schemes", "perfect", "error", "--out", str(out), *extra]


def _spec(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def specs(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("specs")
    return {
        "sweep": _spec(folder, "sweep.toml", SWEEP_SPEC),
        "calibrate": _spec(folder, "calibrate.toml", CALIBRATION_SPEC),
    }


def _argv(command: str, out: Path, specs: dict[str, Path], *extra: str) -> list[str]:
    if command == "reproduce":
        return _reproduce(out, *extra)
    return [command, str(specs[command]), "--out", str(out), "--workers", "1", "--quiet", *extra]


COMMANDS = ("reproduce", "sweep", "calibrate")


@pytest.fixture(scope="module")
def made(specs, tmp_path_factory) -> dict[str, Path]:
    """A finished folder of each command."""
    folders = {}
    for command in COMMANDS:
        out = tmp_path_factory.mktemp(command) / "out"
        assert main(_argv(command, out, specs)) == 0
        folders[command] = out
    return folders


@pytest.fixture
def copies(made, tmp_path) -> dict[str, Path]:
    return {c: Path(shutil.copytree(made[c], tmp_path / c)) for c in COMMANDS}


def _files(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file but the lock, with its bytes and modification time."""
    return {
        p.relative_to(folder).as_posix(): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != LOCK_FILE
    }


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("reverb-twin: error: ") and "\n" not in err, err
    return err


@pytest.mark.parametrize("command", COMMANDS)
def test_a_folder_with_results_is_refused_without_resume_or_force(command, copies, specs, capsys):
    out = copies[command]
    before = _files(out)
    assert main(_argv(command, out, specs)) == 2
    err = _one_line_error(capsys)
    assert str(out) in err and "--resume" in err and "--force" in err, err
    assert _files(out) == before  # nothing deleted, nothing overwritten


@pytest.mark.parametrize("flag", [None, "--force", "--resume"])
@pytest.mark.parametrize("command", COMMANDS)
def test_another_commands_folder_is_refused_and_left_as_it_was(
    command, flag, copies, specs, capsys
):
    for other in COMMANDS:
        if other == command:
            continue
        out = copies[other]
        before = _files(out)
        assert main(_argv(command, out, specs, *filter(None, [flag]))) == 2
        err = _one_line_error(capsys)
        assert f"{out} holds {other} results" in err and f"not {command} results" in err, err
        assert _files(out) == before


def test_force_replaces_a_reproduce_folder(copies, capsys):
    out = copies["reproduce"]
    argv = _reproduce(out, "--force")
    argv[argv.index("error")] = "cost"  # perfect and cost, under another seed
    argv[argv.index("--seed") + 1] = "2"
    assert main(argv) == 0
    assert read_manifest(out)["seed"] == 2
    assert list(scheme_records(read_manifest(out))) == ["perfect", "cost"]
    assert not (out / "episodes" / "error.parquet").exists()  # the old results are gone
    assert not (out / "trajectories" / "error.npz").exists()


def test_force_replaces_a_sweep_folder(copies, specs, tmp_path):
    out = copies["sweep"]
    one_point = _spec(tmp_path, "one.toml", SWEEP_SPEC.replace("[2.0, 3.0]", "[2.5]"))
    assert main(["sweep", str(one_point), "--out", str(out), "--quiet", "--force"]) == 0
    sweep = json.loads((out / "sweep.json").read_text())
    assert [p["overrides"] for p in sweep["points"]] == [{"channel.path_loss_exponent": 2.5}]
    assert sorted(p.name for p in (out / "points").iterdir()) == ["0.parquet"]


def test_force_replaces_a_calibration_folder(copies, specs, tmp_path):
    out = copies["calibrate"]
    text = CALIBRATION_SPEC.replace("eval_seed = 7", "eval_seed = 8")
    other = _spec(tmp_path, "other.toml", text)
    args = ["calibrate", str(other), "--out", str(out), "--workers", "1", "--quiet"]
    assert main([*args, "--resume"]) == 2  # another spec: only --force replaces it
    assert main([*args, "--force"]) == 0
    recorded = json.loads((out / "calibration-manifest.json").read_text())["spec"]
    assert recorded["eval_seed"] == 8
    study = optuna.load_study(study_name=STUDY_NAME, storage=open_storage(out))
    assert study.user_attrs["spec"]["eval_seed"] == 8 and len(study.trials) == 1


def test_resume_keeps_the_verified_schemes_of_a_reproduce_folder(copies, made, capsys):
    out = copies["reproduce"]
    kept = _files(out)["episodes/perfect.parquet"]
    (out / "episodes" / "error.parquet").unlink()
    assert main(_reproduce(out, "--resume")) == 0
    said = capsys.readouterr().out
    assert "rerunning error" in said and "rerunning perfect" not in said
    assert _files(out)["episodes/perfect.parquet"] == kept  # not rewritten
    for name in ("episodes/error.parquet", "summary.csv"):
        assert (out / name).read_bytes() == (made["reproduce"] / name).read_bytes(), name


def test_resume_keeps_the_verified_points_of_a_sweep_folder(copies, made, specs):
    out = copies["sweep"]
    kept = _files(out)["points/0.parquet"]
    (out / "points" / "1.parquet").unlink()
    assert main(_argv("sweep", out, specs, "--resume")) == 0
    assert _files(out)["points/0.parquet"] == kept
    for name in ("points/1.parquet", "summary.parquet", "episodes.parquet"):
        assert (out / name).read_bytes() == (made["sweep"] / name).read_bytes(), name


def test_resume_keeps_the_trials_of_a_calibration_folder(copies, specs):
    out = copies["calibrate"]
    first = optuna.load_study(study_name=STUDY_NAME, storage=open_storage(out)).trials[0]
    assert main(_argv("calibrate", out, specs, "--resume", "--trials", "2")) == 0
    trials = optuna.load_study(study_name=STUDY_NAME, storage=open_storage(out)).trials
    assert len(trials) == 2
    assert (trials[0].params, trials[0].value) == (first.params, first.value)


@pytest.mark.parametrize("command", COMMANDS)
def test_resume_into_a_folder_of_only_a_lock_file_starts_afresh(command, specs, tmp_path):
    """What a kill -9 before the manifest leaves (issue 18)."""
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_FILE).write_text("pid 1: reverb-twin\n")
    assert main(_argv(command, out, specs, "--resume")) == 0
    assert main(_argv(command, tmp_path / "never made", specs, "--resume")) == 0


def test_plot_refuses_a_calibration_folder_and_a_damaged_sweep_json(copies, capsys):
    out = copies["calibrate"]
    assert main(["plot", str(out)]) == 2
    assert f"{out} holds calibrate results" in _one_line_error(capsys)
    sweep_json = copies["sweep"] / "sweep.json"
    sweep_json.write_text('{"kind": "sweep", "format": 1}')
    assert main(["plot", str(copies["sweep"])]) == 2
    assert f"{sweep_json}: field 'spec' is missing" in _one_line_error(capsys)
