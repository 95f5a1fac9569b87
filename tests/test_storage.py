"""Atomic writes, CSV round trips, the manifest and the compatibility check."""

from __future__ import annotations

import json
import re
import subprocess

import numpy as np
import pytest

from reverb_twin.atomic import atomic_write
from reverb_twin.config import Config
from reverb_twin.experiments import storage
from reverb_twin.experiments.storage import (
    ResultsConflictError,
    atomic_save_npz,
    atomic_write_bytes,
    atomic_write_text,
    check_compatible,
    completed_schemes,
    git_revision,
    make_manifest,
    mark_completed,
    read_csv,
    read_manifest,
    write_csv,
    write_manifest,
)


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_atomic_text_and_bytes_write_and_leave_no_temp_files(tmp_path):
    target = tmp_path / "sub" / "a.txt"
    assert atomic_write_text(target, "hello\n") == target
    assert target.read_text() == "hello\n"
    atomic_write_bytes(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert _leftovers(target.parent) == []


def test_failure_mid_write_keeps_the_old_file_and_cleans_up(tmp_path):
    target = tmp_path / "data.txt"
    atomic_write_text(target, "old content")

    def half_then_fail(handle):
        handle.write(b"new con")  # half of the new file reaches the temp file, then a crash
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(target, half_then_fail)
    assert target.read_text() == "old content"
    assert _leftovers(tmp_path) == []


def test_failure_in_npz_writer_keeps_the_old_file(tmp_path):
    target = tmp_path / "x.npz"
    atomic_save_npz(target, a=np.arange(3))

    class Unsaveable:
        def __reduce__(self):
            raise RuntimeError("cannot pickle")

    with pytest.raises((RuntimeError, ValueError)):
        atomic_save_npz(target, a=np.array([Unsaveable()], dtype=object))
    with np.load(target) as data:
        np.testing.assert_array_equal(data["a"], np.arange(3))
    assert _leftovers(tmp_path) == []


def test_npz_round_trip_with_slash_keys(tmp_path):
    rng = np.random.default_rng(0)
    arrays = {"run_0/mean": rng.normal(size=(5, 2)), "xi2": np.array([0.01, 0.001])}
    atomic_save_npz(tmp_path / "t.npz", **arrays)
    with np.load(tmp_path / "t.npz") as data:
        assert set(data.files) == set(arrays)
        np.testing.assert_array_equal(data["run_0/mean"], arrays["run_0/mean"])


def test_csv_round_trip_keeps_full_precision_and_types(tmp_path):
    rng = np.random.default_rng(1)
    values = rng.normal(size=4)
    rows = [
        {"scheme": "reverb", "run": np.int64(i), "ok": np.bool_(i % 2), "x": np.float64(v)}
        for i, v in enumerate(values)
    ]
    write_csv(tmp_path / "r.csv", rows, ["scheme", "run", "ok", "x"])
    back = read_csv(tmp_path / "r.csv")
    assert [r["run"] for r in back] == [0, 1, 2, 3]
    assert [r["ok"] for r in back] == [0, 1, 0, 1]
    assert [r["x"] for r in back] == list(values)  # exact: floats are written with repr
    assert back[0]["scheme"] == "reverb"
    assert read_csv(tmp_path / "r.csv", numeric=False)[0]["run"] == "0"


@pytest.mark.parametrize(
    "row, message",
    [({"a": 1}, r"missing \['b'\]"), ({"a": 1, "b": 2, "c": 3}, r"unexpected \['c'\]")],
)
def test_write_csv_rejects_mismatched_rows_before_writing(tmp_path, row, message):
    target = tmp_path / "r.csv"
    atomic_write_text(target, "keep")
    with pytest.raises(ValueError, match=message):
        write_csv(target, [{"a": 0, "b": 0}, row], ["a", "b"])
    assert target.read_text() == "keep"


def _manifest(config=None, runs=10, seed=3):
    return make_manifest(config or Config(), runs, seed, ["reverb", "perfect"], {"reverb": "p"})


def test_manifest_round_trip_and_resume(tmp_path):
    manifest = _manifest()
    write_manifest(tmp_path, manifest)
    back = read_manifest(tmp_path)
    assert back == json.loads(json.dumps(manifest))
    assert back["config_fingerprint"] == Config().fingerprint()
    assert completed_schemes(tmp_path) == []
    mark_completed(tmp_path, "reverb")
    mark_completed(tmp_path, "reverb")  # idempotent
    mark_completed(tmp_path, "perfect")
    assert completed_schemes(tmp_path) == ["reverb", "perfect"]
    assert completed_schemes(tmp_path / "nothing-here") == []


def test_write_manifest_rejects_incomplete(tmp_path):
    with pytest.raises(ValueError, match="missing"):
        write_manifest(tmp_path, {"config": {}})


def test_read_manifest_errors_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a results folder"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text("{broken")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_manifest(tmp_path)


def test_check_compatible(tmp_path):
    config = Config()
    fp = config.fingerprint()
    assert check_compatible(tmp_path, fp, 10, 3) == []  # empty folder: fine
    write_manifest(tmp_path, _manifest(config, runs=10, seed=3))
    assert check_compatible(tmp_path, fp, 10, 3) == []

    other = config.with_overrides({"twin.max_sensors": 5}).fingerprint()
    assert other != fp
    for args, field in (((other, 10, 3), "config_fingerprint"), ((fp, 11, 3), "runs")):
        with pytest.raises(ResultsConflictError, match=field):
            check_compatible(tmp_path, *args)
    with pytest.raises(ResultsConflictError, match="seed: folder has 3, this run has 4"):
        check_compatible(tmp_path, fp, 10, 4)
    assert issubclass(ResultsConflictError, ValueError)

    differences = check_compatible(tmp_path, other, 11, 4, force=True)
    assert len(differences) == 3


def test_git_revision_format_and_never_fails(monkeypatch):
    revision = git_revision()
    assert revision == "unknown" or re.fullmatch(r"[0-9a-f]{4,40}(-dirty)?", revision)

    def broken(*args, **kwargs):
        raise FileNotFoundError("git")

    monkeypatch.setattr(subprocess, "run", broken)
    assert git_revision() == "unknown"


def test_written_files_are_world_readable(tmp_path):
    path = atomic_write_text(tmp_path / "report.md", "text")
    assert path.stat().st_mode & 0o777 == 0o644


def test_git_revision_ignores_untracked_files_but_not_edits(tmp_path, monkeypatch):
    """Results written into a checkout must not mark its revision dirty; an edit must."""
    repo = tmp_path / "repo"
    package = repo / "pkg"
    package.mkdir(parents=True)
    (package / "mod.py").write_text("x = 1\n")

    def git(*args):
        subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)

    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    monkeypatch.setattr(storage, "__file__", str(package / "mod.py"))
    clean = storage.git_revision()
    assert re.fullmatch(r"[0-9a-f]{4,40}", clean)
    (repo / "results").mkdir()
    (repo / "results" / "episodes.csv").write_text("a\n")
    assert storage.git_revision() == clean
    (package / "mod.py").write_text("x = 2\n")
    assert storage.git_revision() == clean + "-dirty"
