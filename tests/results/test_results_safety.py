"""A results folder under a hostile or unlucky user: damage, concurrent writers, mixed
controllers, impossible sizes and failing paths. Each test reproduces one probe of issue 7.

Every damaged folder is either repaired by ``--resume`` (rows equal runs afterwards, verified)
or refused by ``plot`` with exit code 2 and a message naming the file; never exit 0 on partial
data.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fake_results import rewrite_episodes
from reverb_twin import cli
from reverb_twin.core.loading import load_config
from reverb_twin.results import summaries
from reverb_twin.results.lock import LOCK_FILE, folder_lock
from reverb_twin.results.storage import read_manifest, scheme_records, write_manifest
from reverb_twin.simulation import montecarlo

RUNS = 8
SCHEMES = ["perfect", "error", "cost"]
ARGS = ["--runs", str(RUNS), "--seed", "3", "--heuristic", "--quiet", "--schemes", *SCHEMES]


def _reproduce(out: Path, *extra: str) -> int:
    return cli.main(["reproduce", *ARGS, "--out", str(out), *extra])


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pristine") / "results"
    assert _reproduce(out) == 0
    return out


@pytest.fixture
def folder(pristine, tmp_path) -> Path:
    copy = tmp_path / "results"
    shutil.copytree(pristine, copy)
    return copy


def _verified_rows(out: Path) -> dict[str, int]:
    columns = summaries.read_episodes(out)  # raises unless every scheme is proven complete
    schemes, counts = np.unique(columns["scheme"], return_counts=True)
    return dict(zip(schemes.tolist(), counts.tolist(), strict=True))


def _same_results(a: Path, b: Path) -> bool:
    names = [f"episodes/{s}.parquet" for s in SCHEMES] + ["summary.csv", "summary.json"]
    return all((a / n).read_bytes() == (b / n).read_bytes() for n in names)


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("reverb-twin: error: ") and "\n" not in err, err
    return err


# --- damaged data: plot refuses by name, resume repairs ---------------------------------------
def _cut_out_middle(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3] + data[2 * len(data) // 3 :])


DAMAGE = {
    "deleted": lambda p: p.unlink(),
    "truncated": lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
    "cut in the middle": _cut_out_middle,
    "last bytes cut": lambda p: p.write_bytes(p.read_bytes()[:-9]),
    "empty": lambda p: p.write_bytes(b""),
    "garbage": lambda p: p.write_bytes(os.urandom(300)),
}


def _rows(columns, rows):
    return {k: v[rows] for k, v in columns.items()}


# Valid Parquet tables, recorded with their checksum (a writer bug): the row checks catch them.
WRONG_TABLES = {
    "missing column": lambda c: {k: v for k, v in c.items() if k != "energy_j"},
    "extra column": lambda c: dict(c, extra=c["run"]),
    "columns reordered": lambda c: dict(reversed(c.items())),
    "no rows": lambda c: _rows(c, slice(0, 0)),
    "too few rows": lambda c: _rows(c, slice(0, RUNS - 3)),
    "a run twice": lambda c: _rows(c, [*range(RUNS), RUNS - 1]),
    "runs shifted": lambda c: dict(c, run=c["run"] + 1),
}


def _refused_then_repaired(folder, pristine, path, capsys) -> None:
    assert cli.main(["plot", str(folder)]) == 2
    assert str(path) in _one_line_error(capsys)
    assert _reproduce(folder, "--resume") == 0
    assert "rerunning error" in capsys.readouterr().out
    assert _verified_rows(folder) == dict.fromkeys(SCHEMES, RUNS)
    assert _same_results(folder, pristine)


@pytest.mark.slow
@pytest.mark.parametrize("damage", DAMAGE.values(), ids=DAMAGE.keys())
def test_damaged_episodes_are_refused_by_plot_and_repaired_by_resume(
    folder, pristine, damage, capsys
):
    path = folder / "episodes" / "error.parquet"
    damage(path)
    _refused_then_repaired(folder, pristine, path, capsys)


@pytest.mark.slow
@pytest.mark.parametrize("edit", WRONG_TABLES.values(), ids=WRONG_TABLES.keys())
def test_wrong_tables_with_their_checksum_are_refused_and_repaired(folder, pristine, edit, capsys):
    path = rewrite_episodes(folder, "error", edit)
    _refused_then_repaired(folder, pristine, path, capsys)


@pytest.mark.slow
def test_the_first_bytes_of_a_results_folder_do_not_pass_as_complete(folder, pristine):
    """The folder as a copy cut short would leave it: the first scheme whole, the second
    partly, the rest gone."""
    DAMAGE["truncated"](folder / "episodes" / "error.parquet")
    (folder / "episodes" / "cost.parquet").unlink()
    assert _reproduce(folder, "--resume") == 0
    assert _verified_rows(folder) == dict.fromkeys(SCHEMES, RUNS)
    assert _same_results(folder, pristine)


@pytest.mark.slow
def test_a_folder_with_csv_episodes_is_refused_by_plot_and_rerun_by_resume(
    folder, pristine, capsys
):
    """Format 2 kept episodes/<scheme>.csv: plot says to rerun reproduce; --resume reruns
    every scheme, saying why in one line, and leaves no CSV table behind."""
    manifest = read_manifest(folder)
    manifest["format_version"] = 2
    for scheme, record in manifest["completed"].items():
        record["files"] = {f"episodes/{scheme}.csv": "0" * 64}
        (folder / "episodes" / f"{scheme}.parquet").rename(folder / "episodes" / f"{scheme}.csv")
    write_manifest(folder, manifest)
    assert cli.main(["plot", str(folder)]) == 2
    err = _one_line_error(capsys)
    assert str(folder / "manifest.json") in err and "format version 2" in err
    assert "CSV" in err and "rerun reproduce" in err
    assert _reproduce(folder, "--resume") == 0
    (why,) = [line for line in capsys.readouterr().out.splitlines() if "rerunning" in line]
    assert why.startswith("rerunning every scheme:") and "format version 2" in why
    assert not list((folder / "episodes").glob("*.csv"))
    assert _same_results(folder, pristine)


@pytest.mark.slow
@pytest.mark.parametrize("text", ["{}", "[1, 2]", "garbage", ""])
def test_a_damaged_summary_is_recomputed_from_the_episodes(folder, pristine, text):
    (folder / "summary.json").write_text(text)
    assert cli.main(["plot", str(folder)]) == 0
    assert _same_results(folder, pristine)


@pytest.mark.slow
@pytest.mark.parametrize("text", ["[]", "{broken", "{}"])
def test_a_damaged_manifest_is_refused_by_plot_and_repaired_by_resume(
    folder, pristine, text, capsys
):
    (folder / "manifest.json").write_text(text)
    assert cli.main(["plot", str(folder)]) == 2
    assert "manifest.json" in _one_line_error(capsys)
    assert _reproduce(folder, "--resume") == 0
    assert "rerunning every scheme" in capsys.readouterr().out
    assert _same_results(folder, pristine)


@pytest.mark.slow
def test_a_truncated_trajectory_file_reruns_only_its_scheme(folder, pristine, capsys):
    path = folder / "trajectories" / "cost.npz"
    path.write_bytes(path.read_bytes()[:100])
    assert cli.main(["plot", str(folder)]) == 2
    assert str(path) in _one_line_error(capsys)
    kept = (folder / "episodes" / "error.parquet").stat().st_mtime_ns
    assert _reproduce(folder, "--resume") == 0
    out = capsys.readouterr().out
    assert "rerunning cost" in out and "rerunning error" not in out
    assert (folder / "episodes" / "error.parquet").stat().st_mtime_ns == kept
    assert _same_results(folder, pristine)


@pytest.mark.slow
def test_plot_refuses_an_unfinished_run(folder, capsys):
    manifest = read_manifest(folder)
    del manifest["completed"]["cost"]
    (folder / "manifest.json").write_text(__import__("json").dumps(manifest))
    assert cli.main(["plot", str(folder)]) == 2
    assert "cost did not finish" in _one_line_error(capsys)


# --- one run, one controller ------------------------------------------------------------------
@pytest.mark.slow
def test_resume_refuses_a_change_of_controller(tmp_path, monkeypatch, capsys):
    real, schemes = montecarlo.run_chunk, []

    def killed_after_three(task):  # in this process, the chunks run scheme by scheme
        if task.scheme not in schemes:
            schemes.append(task.scheme)
        if len(schemes) == 4:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(montecarlo, "run_chunk", killed_after_three)
    out = tmp_path / "mixed"
    assert _reproduce(out, "--schemes", *SCHEMES, "traditional") == 130
    assert len(read_manifest(out)["completed"]) == 3
    capsys.readouterr()
    monkeypatch.setattr(montecarlo, "run_chunk", real)
    shipped = ["reproduce", "--runs", str(RUNS), "--seed", "3", "--quiet", "--out", str(out)]
    shipped += ["--schemes", *SCHEMES, "traditional"]
    assert cli.main([*shipped, "--resume"]) == 2
    assert "controller: folder has 'heuristic', this run has 'shipped'" in _one_line_error(capsys)
    assert _reproduce(out, "--resume", "--schemes", *SCHEMES, "traditional") == 0
    records = scheme_records(read_manifest(out))
    assert all(r.controller.startswith("energy-pumping heuristic") for r in records.values())


# --- one writer per folder --------------------------------------------------------------------
@pytest.mark.slow
def test_a_second_writer_fails_at_once_naming_the_holder(tmp_path, capsys):
    out = tmp_path / "busy"
    with folder_lock(out, "reverb-twin reproduce --out busy"):
        for argv in (
            ["reproduce", *ARGS, "--out", str(out)],
            ["reproduce", *ARGS, "--out", str(out), "--force"],
            ["train", "--scheme", "perfect", "--out", str(out), "--quiet"],
        ):
            started = time.monotonic()
            assert cli.main(argv) == 2
            assert time.monotonic() - started < 5
            err = _one_line_error(capsys)
            assert f"in use by another reverb-twin (pid {os.getpid()}: reverb-twin" in err
    assert _reproduce(out) == 0  # released when the holder is done


# A real `reproduce` whose first scheme waits for a file to appear: it holds the folder's lock
# for as long as the test needs, however slow the machine.
HELD_RUN = """
import sys, time
from pathlib import Path
from reverb_twin import cli
from reverb_twin.simulation import montecarlo
real = montecarlo.run_chunk
def waiting(task):
    while not Path(sys.argv[1]).exists():
        time.sleep(0.01)
    return real(task)
montecarlo.run_chunk = waiting
sys.exit(cli.main(sys.argv[2:]))
"""


OTHER_ALPHA = "channel.path_loss_exponent=3"


@pytest.mark.slow
def test_two_processes_one_folder(tmp_path):
    """The probe as written: a long run, then a forced run of another config into its folder."""
    out, go = tmp_path / "shared", tmp_path / "go"
    args = ["reproduce", "--runs", "300", "--heuristic", "--quiet", "--out", str(out)]
    args += ["--workers", "1"]  # the chunks in the process whose run_chunk waits
    first = subprocess.Popen(
        [sys.executable, "-c", HELD_RUN, str(go), *args, "--schemes", "perfect", "error"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while f"pid {first.pid}" not in _read(out / LOCK_FILE) and time.monotonic() < deadline:
        time.sleep(0.02)
    second = subprocess.run(
        [sys.executable, "-m", "reverb_twin.cli", *args, "--force", "--set", OTHER_ALPHA],
        capture_output=True,
        text=True,
        timeout=120,
    )
    go.touch()
    assert second.returncode == 2 and f"pid {first.pid}" in second.stderr, second.stderr
    assert first.wait(timeout=300) == 0, first.stderr.read()
    alpha = load_config().channel.path_loss_exponent  # the first run's, not OTHER_ALPHA's
    assert alpha != 3 and read_manifest(out)["config"]["channel"]["path_loss_exponent"] == alpha
    assert _verified_rows(out) == {"perfect": 300, "error": 300}


def _read(path: Path) -> str:
    try:
        return path.read_text()
    except FileNotFoundError:
        return ""


# --- impossible sizes and non-finite numbers ------------------------------------------------
def test_a_billion_runs_are_refused_before_anything_is_written(tmp_path, monkeypatch, capsys):
    # Memory does not grow with the runs (they stream to disk); the disk's free space decides.
    from reverb_twin.studies import reproduce

    usage = reproduce.shutil.disk_usage(tmp_path)
    monkeypatch.setattr(reproduce.shutil, "disk_usage", lambda _: usage._replace(free=100 * 2**30))
    out = tmp_path / "huge"
    assert cli.main(["reproduce", "--runs", "1000000000", "--heuristic", "--out", str(out)]) == 2
    assert re.search(r"runs = 1000000000 needs about \d+\.\d GiB of disk", _one_line_error(capsys))
    assert not (out / "manifest.json").exists()


def test_non_finite_power_is_never_marked_complete(tmp_path, monkeypatch, capsys):
    from reverb_twin.core import twin

    def nan_power(distance, channel, method=None):
        return np.full(np.shape(distance), np.nan)

    monkeypatch.setattr(twin, "required_power", nan_power)
    out = tmp_path / "nan"
    assert _reproduce(out, "--schemes", "error") == 2
    assert "power" in _one_line_error(capsys)
    assert read_manifest(out)["completed"] == {}
    assert not (out / "episodes" / "error.parquet").exists()


# --- paths that cannot be written -------------------------------------------------------------
def test_out_at_a_file_or_under_a_file(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("keep")
    for out in (afile, afile / "below"):
        assert _reproduce(out) == 2
        assert str(afile) in _one_line_error(capsys)
    assert afile.read_text() == "keep"


@pytest.mark.parametrize(
    "target, code, names_path",
    [
        ("reverb_twin.results.lock.os.open", errno.EROFS, True),  # open() names its path itself
        ("reverb_twin.results.atomic.os.fsync", errno.ENOSPC, False),  # fsync(fd) does not
    ],
)
def test_read_only_mounts_and_full_disks_name_the_path(
    tmp_path, monkeypatch, capsys, target, code, names_path
):
    def fail(*args, **kwargs):
        raise OSError(code, os.strerror(code), *(args[:1] if names_path else ()))

    out = tmp_path / "disk"
    out.mkdir()
    monkeypatch.setattr(target, fail)
    assert _reproduce(out) == 2
    err = _one_line_error(capsys)
    assert os.strerror(code) in err and str(out) in err


def test_an_unfit_controller_is_refused_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "never"
    argv = ["reproduce", "--set", "plant.name=pendulum", "--heuristic", "--runs", "3"]
    assert cli.main([*argv, "--quiet", "--out", str(out)]) == 2
    assert "heuristic drives mountain_car" in _one_line_error(capsys)
    assert not out.exists()
