"""ResultsFolder: what a results folder's manifest says, read through one type."""

from __future__ import annotations

import numpy as np
import pytest

from fake_results import make_fake_results
from reverb_twin.reporting.paper import is_paper_scenario
from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.folder import ResultsFolder


def test_a_folder_reports_its_plant_requirement_capacity_and_schemes(tmp_path):
    folder = make_fake_results(tmp_path, np.random.default_rng(3), schemes=("reverb", "error"))
    results = ResultsFolder(folder)
    assert results.has_manifest and is_paper_scenario(results)
    assert results.features == ["position", "velocity"]
    assert results.units == {"position": "m", "velocity": "m/QI"}
    assert results.goal_lines == {"position": 0.45}
    assert results.xi2 == {"position": 0.01, "velocity": 0.001}
    assert results.max_sensors == 10
    assert list(results.records) == ["reverb", "error"] and results.unfinished == []
    assert len(results.episodes()["run"]) == 2 * 20
    steps = results.episodes(["scheme", "steps"])
    assert list(steps) == ["scheme", "steps"]
    assert steps["steps"].tolist() == results.episodes()["steps"].tolist()
    np.testing.assert_array_equal(results.xi2_array(2), [0.01, 0.001])
    assert results.xi2_array(3) is None


def test_a_folder_without_a_manifest_gives_neutral_answers(tmp_path):
    results = ResultsFolder(tmp_path)
    assert not results.has_manifest
    assert results.config == {} and results.plant is None and results.features == []
    assert results.units == {} and results.max_sensors is None
    with pytest.raises(FileNotFoundError, match="not a results folder"):
        _ = results.records


def test_a_damaged_manifest_is_refused(tmp_path):
    (tmp_path / "manifest.json").write_text("[]")
    with pytest.raises(ResultsDamagedError, match="holds a list"):
        _ = ResultsFolder(tmp_path).manifest
