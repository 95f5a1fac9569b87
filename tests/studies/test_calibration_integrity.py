"""A calibration folder is verified as reproduce's is: another command's folder is refused
even when its manifest is lost, and ``--resume`` refuses a journal that was edited, cut or
deleted (exit 2, one line naming the file) rather than report a best trial it cannot vouch for.

Tiny runs throughout: the heuristic controller, 30-QI episodes, two runs, two trials."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from reverb_twin.cli import main
from reverb_twin.results.formats import CALIBRATE, FORMATS, REPRODUCE, SWEEP
from reverb_twin.results.lock import LOCK_FILE
from reverb_twin.studies import reproduce
from reverb_twin.studies.calibration import journal, outputs
from reverb_twin.studies.sweep import runner as sweep_runner
from tiny_specs import CALIBRATION_SPEC


@pytest.fixture(scope="module")
def spec(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "spec.toml"
    path.write_text(CALIBRATION_SPEC, encoding="utf-8")
    return path


def _args(spec: Path, out: Path, *extra: str) -> list[str]:
    return ["calibrate", str(spec), "--out", str(out), "--workers", "1", "--quiet", *extra]


@pytest.fixture(scope="module")
def made(spec, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("made") / "out"
    assert main(_args(spec, out)) == 0
    return out


@pytest.fixture
def folder(made, tmp_path) -> Path:
    return Path(shutil.copytree(made, tmp_path / "out"))


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("reverb-twin: error: ") and "\n" not in err, err
    return err


def _edit_best_loss(path: Path, value: float) -> None:
    """Set the loss Optuna records for the first told trial to ``value``."""
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    for i, line in enumerate(lines):
        record = json.loads(line)
        if record.get("values"):
            record["values"] = [value]
            lines[i] = json.dumps(record) + "\n"
            break
    else:
        raise AssertionError("no told trial in the journal")
    path.write_text("".join(lines), encoding="utf-8")


def test_each_command_s_marks_are_outputs_of_that_command_alone():
    written = {
        REPRODUCE.kind: set(reproduce.OUTPUTS),
        SWEEP.kind: set(sweep_runner.OUTPUTS),
        CALIBRATE.kind: set(outputs.OUTPUTS),
    }
    for fmt in FORMATS:
        assert fmt.marks and set(fmt.marks) <= written[fmt.kind], fmt.kind
        for other in FORMATS:
            if other.kind != fmt.kind:
                assert not set(fmt.marks) & written[other.kind], (fmt.kind, other.kind)


@pytest.mark.slow
@pytest.mark.parametrize("flag", [None, "--force", "--resume"])
def test_a_reproduce_folder_that_lost_its_manifest_is_refused_untouched(
    spec, tmp_path, capsys, flag
):
    out = tmp_path / "results"
    (out / "episodes").mkdir(parents=True)
    (out / "episodes" / "perfect.parquet").write_bytes(b"episodes")
    (out / "report.md").write_text("reproduce's report\n", encoding="utf-8")
    assert main(_args(spec, out, *filter(None, [flag]))) == 2
    err = _one_line_error(capsys)
    assert f"{out} holds reproduce results (episodes), not calibrate results" in err, err
    assert (out / "report.md").read_text(encoding="utf-8") == "reproduce's report\n"
    assert sorted(p.name for p in out.iterdir() if p.name != LOCK_FILE) == ["episodes", "report.md"]


@pytest.mark.slow
def test_a_journal_whose_loss_was_edited_is_refused(folder, spec, capsys):
    path = folder / "study.journal"
    _edit_best_loss(path, -1.0)  # impossible: the loss is a sum of squares
    before = (folder / "report.md").read_bytes()
    assert main(_args(spec, folder, "--resume")) == 2
    err = _one_line_error(capsys)
    assert str(path) in err and "cannot be verified" in err and "--force" in err, err
    assert (folder / "report.md").read_bytes() == before


@pytest.mark.slow
def test_a_loss_that_is_not_its_figures_loss_is_refused_even_when_resealed(folder, spec, capsys):
    path = folder / "study.journal"
    _edit_best_loss(path, -1.0)
    manifest_path = folder / CALIBRATE.file
    manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    manifest[journal.SEAL] = journal.seal(path)  # an editor who also fixes the digest
    manifest_path.write_text(json.dumps(manifest), encoding="utf-8")
    assert main(_args(spec, folder, "--resume")) == 2
    err = _one_line_error(capsys)
    assert str(path) in err and "trial 0's loss -1.0 is not the loss of its" in err, err


@pytest.mark.slow
def test_a_deleted_journal_is_refused_naming_it_and_force_starts_afresh(folder, spec, capsys):
    path = folder / "study.journal"
    path.unlink()
    assert main(_args(spec, folder, "--resume")) == 2
    err = _one_line_error(capsys)
    assert f"{path} does not exist" in err and "--force" in err, err
    assert not path.exists()
    assert main(_args(spec, folder, "--force")) == 0
    assert path.is_file()


@pytest.mark.slow
def test_a_journal_cut_mid_record_is_refused_naming_the_file_and_the_folder(folder, spec, capsys):
    path = folder / "study.journal"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 40])  # inside the last record
    assert main(_args(spec, folder, "--resume")) == 2
    err = _one_line_error(capsys)
    assert f"{path} is cut" in err and f"calibration in {folder}" in err, err


@pytest.mark.slow
def test_a_tail_after_the_last_seal_is_cut_off_and_resume_goes_on(folder, made, spec, capsys):
    path = folder / "study.journal"
    sealed = path.read_bytes()
    with path.open("ab") as f:  # a killed run's last, unsealed write, half done
        f.write(b'{"op_code": 4, "worker_id": "x", "study_id": 0, "datetime_st')
    assert main(_args(spec, folder, "--resume")) == 0
    assert "bytes after the last sealed trial cut off" in capsys.readouterr().out
    assert path.read_bytes().startswith(sealed)
    assert (folder / "trials.parquet").read_bytes() == (made / "trials.parquet").read_bytes()
