"""The results-folder base: one manifest reader for every command's format, and one rule for
a folder's life (refuse another command's folder; results need --resume or --force; --force
replaces; --resume keeps what verifies)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from reverb_twin.results import manifest
from reverb_twin.results.errors import ResultsConflictError, ResultsDamagedError
from reverb_twin.results.formats import CALIBRATE, FORMATS, REPRODUCE, SWEEP
from reverb_twin.results.lifecycle import Previous, open_results, prepare
from reverb_twin.results.lock import LOCK_FILE

OUTPUTS = ("tables", "table.csv")
"""Outputs of a test command: none is any real command's mark (results.formats), so a folder
belongs to a command through its manifest alone."""


def _valid(fmt: manifest.ManifestFormat, **changes) -> dict:
    """The smallest manifest of ``fmt`` that the reader accepts."""
    values = {dict: {}, list: [], str: "x", int: 1}
    data = {fmt.version_key: fmt.version, "kind": fmt.kind}
    data |= {name: values[kind] for name, kind in fmt.fields.items()}
    if fmt is SWEEP:
        data["spec"] = {"runs": 5}
    return data | changes


def _write(folder: Path, fmt: manifest.ManifestFormat, data) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / fmt.file
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def _with_results(folder: Path, fmt=REPRODUCE, **changes) -> Path:
    """A folder holding ``fmt``'s manifest and two outputs, and a file of nobody's."""
    _write(folder, fmt, _valid(fmt, **changes))
    (folder / "tables").mkdir()
    (folder / "tables" / "perfect.parquet").write_bytes(b"rows")
    (folder / "table.csv").write_text("scheme\n")
    (folder / "notes.txt").write_text("mine")
    return folder


# --- one manifest reader ------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.kind)
def test_every_format_round_trips_through_the_one_reader(tmp_path, fmt):
    data = _valid(fmt, command="reverb-twin x")
    path = manifest.write_manifest(tmp_path, fmt, data)
    assert path == tmp_path / fmt.file
    assert manifest.read_manifest(tmp_path, fmt) == data
    assert manifest.read_previous(tmp_path, fmt) == (data, None)


DAMAGE = {
    "not JSON": ("{broken", "is not valid JSON"),
    "a list": ("[1, 2]", "holds a list, not an object"),
    "another kind": ({"kind": "elsewhere"}, "kind = 'elsewhere'"),
    "a future version": ({"version": 99}, "has format version 99"),
    "a field missing": ({"drop": True}, "is missing or not a"),
    "a field of the wrong type": ({"wrong": True}, "is missing or not a"),
}


def _damaged(fmt: manifest.ManifestFormat, how) -> str | dict:
    if isinstance(how, str):
        return how
    data = _valid(fmt)
    first = next(iter(fmt.fields))
    if "kind" in how:
        data["kind"] = how["kind"]
    if "version" in how:
        data[fmt.version_key] = how["version"]
    if "drop" in how:
        del data[first]
    if "wrong" in how:
        data[first] = True  # a bool is no dict, nor an int
    return data


@pytest.mark.parametrize("damage", DAMAGE, ids=list(DAMAGE))
@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.kind)
def test_the_reader_refuses_a_damaged_manifest_naming_the_file(tmp_path, fmt, damage):
    how, message = DAMAGE[damage]
    path = _write(tmp_path, fmt, _damaged(fmt, how))
    with pytest.raises(ResultsDamagedError) as refused:
        manifest.read_manifest(tmp_path, fmt)
    assert str(path) in str(refused.value) and message in str(refused.value)
    assert manifest.read_previous(tmp_path, fmt) == (None, str(refused.value))


def test_a_missing_manifest_names_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match=f"{tmp_path} is not a sweep folder"):
        manifest.read_manifest(tmp_path, SWEEP)
    assert manifest.read_previous(tmp_path, SWEEP) == (None, None)


def test_a_reproduce_manifest_from_before_the_kind_field_is_read(tmp_path):
    data = _valid(REPRODUCE)
    del data["kind"]
    _write(tmp_path, REPRODUCE, data)
    assert manifest.read_manifest(tmp_path, REPRODUCE) == data
    _write(tmp_path, SWEEP, {k: v for k, v in _valid(SWEEP).items() if k != "kind"})
    with pytest.raises(ResultsDamagedError, match="is not a sweep manifest"):
        manifest.read_manifest(tmp_path, SWEEP)


def test_write_refuses_a_manifest_without_its_fields(tmp_path):
    missing = r"manifest is missing \['completed', 'fields', 'points', 'policies'\]"
    with pytest.raises(ValueError, match=missing):
        manifest.write_manifest(tmp_path, SWEEP, {"format": 1, "spec": {}})
    assert not (tmp_path / SWEEP.file).exists()


def test_identities_are_compared_as_json_gives_them_back():
    recorded = {"seeds": [0, 1], "runs": 5}
    assert manifest.compare(CALIBRATE, recorded, {"seeds": (0, 1), "runs": 5}) == []
    assert manifest.compare(CALIBRATE, recorded, {"seeds": (0, 1), "runs": 6, "x": 1}) == [
        "runs: folder has 5, this spec has 6",
        "x: folder has None, this spec has 1",
    ]


def test_a_sweep_of_other_points_is_said_by_point():
    old = _valid(SWEEP, fields=["a"], points=[{"config_fingerprint": f} for f in "pqr"])
    moved = old | {"points": [{"config_fingerprint": f} for f in "pxr"]}
    fewer = old | {"points": old["points"][:2]}
    assert manifest.differences(SWEEP, old, moved) == [
        "points [1]: their configs differ (config fingerprint)"
    ]
    assert manifest.differences(SWEEP, old, fewer) == ["points: folder has 3, this spec has 2"]


# --- one rule -----------------------------------------------------------------------------------
@pytest.mark.parametrize("flags", [{}, {"resume": True}, {"force": True}])
def test_an_empty_a_missing_or_a_lock_only_folder_is_a_fresh_start(tmp_path, flags):
    (tmp_path / "locked").mkdir()
    (tmp_path / "locked" / LOCK_FILE).write_text("pid 1: reverb-twin reproduce\n")
    (tmp_path / "empty").mkdir()
    for name in ("locked", "empty", "missing/below"):
        folder = tmp_path / name
        with open_results(folder, REPRODUCE, _valid(REPRODUCE), OUTPUTS, **flags) as previous:
            assert previous == Previous()
            assert (folder / LOCK_FILE).is_file()  # the lock is held in the block


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.kind)
def test_a_folder_with_results_needs_resume_or_force(tmp_path, fmt):
    folder = _with_results(tmp_path / "out", fmt)
    before = sorted(p.name for p in folder.rglob("*"))
    with pytest.raises(ResultsConflictError) as refused:
        prepare(folder, fmt, _valid(fmt), OUTPUTS, resume=False, force=False)
    message = str(refused.value)
    assert message == (
        f"{folder} already holds {fmt.kind} results: pass --resume to keep what verifies and "
        "run the rest, or --force to replace them"
    )
    assert sorted(p.name for p in folder.rglob("*")) == before


def test_outputs_without_a_manifest_are_results_too(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "table.csv").write_text("scheme\n")
    with pytest.raises(ResultsConflictError, match="pass --resume"):
        prepare(folder, REPRODUCE, _valid(REPRODUCE), OUTPUTS, resume=False, force=False)
    assert (folder / "table.csv").is_file()


@pytest.mark.parametrize("flags", [{}, {"resume": True}, {"force": True}])
@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.kind)
def test_another_commands_folder_is_refused_even_with_force(tmp_path, fmt, flags):
    for other in FORMATS:
        if other is fmt:
            continue
        folder = _with_results(tmp_path / other.kind, other)
        with pytest.raises(ResultsConflictError) as refused:
            prepare(folder, fmt, _valid(fmt), OUTPUTS, **{"resume": False, "force": False} | flags)
        assert str(refused.value) == (
            f"{folder} holds {other.kind} results ({other.file}), not {fmt.kind} results: "
            f"choose another output folder (--force replaces only {fmt.kind}'s own results)"
        )
        assert (folder / other.file).is_file() and (folder / "table.csv").is_file()


@pytest.mark.parametrize("resume", [False, True])
def test_another_experiment_needs_force_which_replaces_it(tmp_path, resume):
    folder = _with_results(tmp_path / "out", seed=1)
    new = _valid(REPRODUCE, seed=2)
    with pytest.raises(ResultsConflictError) as refused:
        prepare(folder, REPRODUCE, new, OUTPUTS, resume=resume, force=False)
    assert str(refused.value) == (
        f"{folder} already holds reproduce results of a different experiment (seed: folder has "
        "1, this run has 2): choose another output folder, or pass --force to replace them"
    )
    assert prepare(folder, REPRODUCE, new, OUTPUTS, resume=resume, force=True) == Previous()
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt"]  # only its own outputs go


def test_force_replaces_the_same_experiment_too(tmp_path):
    folder = _with_results(tmp_path / "out")
    assert prepare(folder, REPRODUCE, _valid(REPRODUCE), OUTPUTS, False, True) == Previous()
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt"]


@pytest.mark.parametrize("force", [False, True])
def test_resume_hands_over_the_checked_manifest_and_deletes_nothing(tmp_path, force):
    folder = _with_results(tmp_path / "out")
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    previous = prepare(folder, REPRODUCE, _valid(REPRODUCE), OUTPUTS, True, force)
    assert previous == Previous(manifest.read_manifest(folder, REPRODUCE))
    assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before


def test_resume_of_an_unreadable_manifest_starts_afresh_saying_why(tmp_path):
    folder = _with_results(tmp_path / "out")
    path = _write(folder, REPRODUCE, "[]")
    previous = prepare(folder, REPRODUCE, _valid(REPRODUCE), OUTPUTS, True, False)
    assert previous == Previous(problem=f"{path} holds a list, not an object")
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt"]
    lost = _with_results(tmp_path / "lost")
    (lost / REPRODUCE.file).unlink()
    previous = prepare(lost, REPRODUCE, _valid(REPRODUCE), OUTPUTS, True, False)
    assert previous == Previous(problem=f"{lost / REPRODUCE.file} does not exist")
