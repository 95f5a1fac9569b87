"""Atomic writes, episode tables, CSV round trips, the manifest and the compatibility check."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess

import numpy as np
import pytest

from fake_results import read_csv, write_episodes
from reverb_twin.core.loading import load_config
from reverb_twin.results import storage
from reverb_twin.results.atomic import atomic_write, atomic_write_bytes, atomic_write_text
from reverb_twin.results.errors import ResultsConflictError, ResultsDamagedError
from reverb_twin.results.storage import (
    atomic_save_npz,
    check_compatible,
    episode_writer,
    git_revision,
    make_manifest,
    read_manifest,
    record_scheme,
    scheme_records,
    verify_files,
    write_csv,
    write_manifest,
)
from reverb_twin.results.tables import iter_row_groups, read_table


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


def _manifest(config=None, runs=10, seed=3, controller="shipped"):
    return make_manifest(config or load_config(), runs, seed, ["reverb", "perfect"], controller)


def test_manifest_round_trip_and_records(tmp_path):
    manifest = _manifest()
    write_manifest(tmp_path, manifest)
    back = read_manifest(tmp_path)
    assert back == json.loads(json.dumps(manifest))
    assert back["config_fingerprint"] == load_config().fingerprint()
    assert scheme_records(back) == {}
    data = atomic_write_text(tmp_path / "episodes" / "reverb.parquet", "run\n0\n1\n")
    record_scheme(tmp_path, "reverb", [data], (0, 2), "PPO", "reverb-twin reproduce")
    record_scheme(tmp_path, "reverb", [data], (0, 2), "PPO", "reverb-twin reproduce")  # once
    (record,) = scheme_records(read_manifest(tmp_path)).values()
    assert record.files == {"episodes/reverb.parquet": hashlib.sha256(b"run\n0\n1\n").hexdigest()}
    assert record.rows == 2 and record.run_range == (0, 2) and record.controller == "PPO"
    assert verify_files(tmp_path, record) == []
    data.write_text("run\n0\n")
    assert verify_files(tmp_path, record) == [
        f"{data} has changed since it was written (sha256 differs)"
    ]
    data.unlink()
    assert verify_files(tmp_path, record) == [f"{data} is missing"]


def test_write_manifest_rejects_incomplete(tmp_path):
    with pytest.raises(ValueError, match="missing"):
        write_manifest(tmp_path, {"config": {}})


@pytest.mark.parametrize(
    "text, message",
    [
        ("{broken", "not valid JSON"),
        ("[]", "holds a list, not an object"),
        ("[1, 2]", "holds a list, not an object"),
        ("{}", "format version None"),
        ('{"format_version": 1, "completed": ["reverb"]}', "format version 1.*0.1.0"),
        ('{"format_version": 2}', "format version 2.*CSV.*rerun reproduce"),
        ('{"format_version": 9}', "format version 9.*does not read it"),
        ('{"format_version": 4}', "field 'config' is missing"),
    ],
)
def test_read_manifest_errors_are_clear(tmp_path, text, message):
    with pytest.raises(FileNotFoundError, match="not a results folder"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(text)
    with pytest.raises(ResultsDamagedError, match=message):
        read_manifest(tmp_path)


@pytest.mark.parametrize(
    "record, message",
    [
        ("x", "is not an object"),
        ({"rows": 2}, "lacks or garbles"),
        ({"rows": 3, "run_range": [0, 2], "files": {}, "controller": "c"}, "do not agree"),
        ({"rows": 2, "run_range": [0, 2], "files": [], "controller": "c"}, "files must map"),
        ({"rows": 2, "run_range": [0, 2], "files": {}, "controller": 5}, "must be strings"),
    ],
)
def test_a_garbled_scheme_record_is_refused(tmp_path, record, message):
    manifest = _manifest()
    manifest["completed"] = {"reverb": record}
    write_manifest(tmp_path, manifest)
    with pytest.raises(ResultsDamagedError, match=message):
        read_manifest(tmp_path)


def test_check_compatible(tmp_path):
    config = load_config()
    fp = config.fingerprint()
    assert check_compatible(tmp_path, _manifest(config)) == []  # empty folder: fine
    write_manifest(tmp_path, _manifest(config, runs=10, seed=3))
    assert check_compatible(tmp_path, _manifest(config, runs=10, seed=3)) == []

    other = config.with_overrides({"twin.max_sensors": 5})
    assert other.fingerprint() != fp
    for manifest, field in (
        (_manifest(other), "config_fingerprint"),
        (_manifest(config, runs=11), "runs"),
        (_manifest(config, controller="heuristic"), "controller"),
    ):
        with pytest.raises(ResultsConflictError, match=field):
            check_compatible(tmp_path, manifest)
    with pytest.raises(ResultsConflictError, match="seed: folder has 3, this run has 4"):
        check_compatible(tmp_path, _manifest(config, seed=4))
    assert issubclass(ResultsConflictError, ValueError)

    differences = check_compatible(tmp_path, _manifest(other, 11, 4, "train"), force=True)
    assert len(differences) == 4


def _episode_table(n):
    return {
        "scheme": np.full(n, "reverb"),
        "run": np.arange(n),
        "x": np.random.default_rng(n).normal(size=n) * 1e-300,
    }


def test_episodes_round_trip_exactly_in_row_groups(tmp_path):
    columns = _episode_table(10)
    path = write_episodes(tmp_path / "episodes" / "reverb.parquet", columns, chunk_rows=4)
    assert [len(g["run"]) for g in iter_row_groups(path)] == [4, 4, 2]
    back = read_table(path)
    assert list(back) == list(columns)
    assert back["run"].dtype == np.int64 and back["x"].tolist() == columns["x"].tolist()
    assert back["scheme"].tolist() == columns["scheme"].tolist()
    assert _leftovers(path.parent) == []
    with pytest.raises(ValueError, match="differ in length"):
        write_episodes(tmp_path / "u.parquet", {"a": np.arange(2), "b": np.arange(3)}, None)
    assert not (tmp_path / "u.parquet").exists()


def test_episode_writer_streams_chunks_and_writes_nothing_on_failure(tmp_path):
    path = tmp_path / "episodes" / "reverb.parquet"
    columns = _episode_table(9)
    with episode_writer(path) as writer:
        for start in (0, 3, 6):
            writer.write({k: v[start : start + 3] for k, v in columns.items()})
            assert not path.exists()  # the file appears only when the block ends
    assert [g["run"].tolist() for g in iter_row_groups(path, ["run"])] == [
        [0, 1, 2],
        [3, 4, 5],
        [6, 7, 8],
    ]
    assert read_table(path)["x"].tolist() == columns["x"].tolist()
    with pytest.raises(RuntimeError, match="killed"), episode_writer(path) as writer:
        writer.write(_episode_table(2))
        raise RuntimeError("killed")
    assert read_table(path)["run"].tolist() == list(range(9))  # the old table, untouched
    assert _leftovers(path.parent) == []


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
