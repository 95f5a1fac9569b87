"""The figures: drawn from a fake results folder, valid PNGs, clear errors when data are missing."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from fake_results import make_fake_results
from reverb_twin.reporting import figures
from reverb_twin.reporting.figures import (
    MissingDataError,
    draw_all,
    fig3_state_space,
    fig3_trajectories,
    fig4_power_mrmse,
    fig5_uncertainty_evolution,
    fig_optimality_gap,
    load_trajectory,
    trajectory_runs,
)
from reverb_twin.results.summaries import write_summary

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ALL = [
    "fig3_trajectories.png",
    "fig3_state_space.png",
    "fig4_power_mrmse.png",
    "fig5_uncertainty_evolution.png",
]


@pytest.fixture(scope="module")
def full_folder(tmp_path_factory):
    folder = make_fake_results(tmp_path_factory.mktemp("full"), np.random.default_rng(0))
    write_summary(folder)
    return folder


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path.name} is not a PNG"
    # IHDR: width and height are the big-endian 32-bit ints at bytes 16..24
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_draw_all_writes_four_valid_pngs(full_folder):
    notes: list[str] = []
    paths = draw_all(full_folder, notes)
    assert [p.name for p in paths] == ALL
    # The fake REVERB runs were not scored against optimal: the gap figure says so.
    assert notes == [
        "fig_optimality_gap.png skipped: "
        f"{full_folder / 'trajectories' / 'reverb.npz'} holds no shadow_optimal_power: reverb's "
        "runs were not scored against optimal"
    ]
    for path in paths:
        assert path.stat().st_size > 10_000, f"{path.name} is suspiciously small"
        width, height = _png_size(path)
        assert 600 <= width <= 4000 and 400 <= height <= 3000
    assert not [p for p in full_folder.iterdir() if p.name.endswith(".tmp")]


def test_subset_of_schemes(tmp_path):
    folder = make_fake_results(
        tmp_path, np.random.default_rng(1), schemes=("reverb", "perfect"), runs=4
    )
    write_summary(folder)
    # only the figures with one panel or bar per scheme depend on the subset
    assert fig4_power_mrmse(folder).stat().st_size > 10_000
    wide, _ = _png_size(fig3_trajectories(folder))
    # two panels, not three: narrower than the full figure
    assert wide < 2 / 3 * 2200


def test_missing_data_raise_clear_errors_and_draw_all_skips(tmp_path):
    folder = make_fake_results(
        tmp_path,
        np.random.default_rng(2),
        schemes=("perfect", "cost"),
        runs=3,
        trajectories=False,
    )
    with pytest.raises(MissingDataError, match="no trajectories"):
        fig3_trajectories(folder)
    with pytest.raises(MissingDataError, match=r"state_space\.npz does not exist"):
        fig3_state_space(folder)
    with pytest.raises(MissingDataError, match=r"summary\.json does not exist"):
        fig4_power_mrmse(folder)
    with pytest.raises(MissingDataError, match="no stored trajectory for 'reverb'"):
        fig5_uncertainty_evolution(folder)
    with pytest.raises(MissingDataError, match="no stored trajectory for 'reverb'"):
        fig_optimality_gap(folder)
    assert issubclass(MissingDataError, FileNotFoundError)

    write_summary(folder)
    notes: list[str] = []
    paths = draw_all(folder, notes)
    assert [p.name for p in paths] == ["fig4_power_mrmse.png"]
    assert len(notes) == 4 and all("skipped" in n for n in notes)
    assert not (folder / "fig3_trajectories.png").exists()


def test_load_trajectory_runs(full_folder, tmp_path):
    assert trajectory_runs(full_folder, "reverb") == [0]
    assert trajectory_runs(full_folder, "nope") == []
    episode = load_trajectory(full_folder, "reverb")
    assert episode["run"] == 0
    assert episode["feature_names"] == ["position", "velocity"]
    t = len(episode["action"])
    assert episode["mask"].shape == (t, 20) and episode["variance"].shape == (t, 2)
    with pytest.raises(MissingDataError, match="no run 3"):
        load_trajectory(full_folder, "reverb", run=3)

    copy = tmp_path / "copy"
    shutil.copytree(full_folder, copy)
    with np.load(copy / "trajectories" / "reverb.npz") as data:
        arrays = {k: data[k] for k in data.files if not k.endswith("/mask")}
    np.savez(copy / "trajectories" / "reverb.npz", **arrays)
    with pytest.raises(MissingDataError, match=r"lacks the arrays \['mask'\]"):
        load_trajectory(copy, "reverb")


def test_state_space_shape_mismatch_is_an_error(full_folder, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(full_folder, copy)
    with np.load(copy / "state_space.npz") as data:
        arrays = {k: data[k] for k in data.files}
    arrays["count"] = arrays["count"][:-1]
    np.savez(copy / "state_space.npz", **arrays)
    with pytest.raises(ValueError, match="count has shape"):
        fig3_state_space(copy)


def test_empty_and_flat_state_space_still_draw(full_folder, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(full_folder, copy)
    with np.load(copy / "state_space.npz") as data:
        arrays = {k: data[k] for k in data.files}
    count = np.zeros_like(arrays["count"])
    count[3, 4] = 5  # one bin only: a flat colour scale
    arrays.update(
        count=count,
        sum_std_x=count * 0.1,
        sum_std_y=count * 0.03,
        sum_sensors=count * 2.0,
        sum_asks=count * 0.5,
    )
    np.savez(copy / "state_space.npz", **arrays)
    assert fig3_state_space(copy).stat().st_size > 10_000


def test_log_scale_chosen_when_values_span_decades(full_folder, tmp_path):
    assert figures._wants_log([0.0, 0.01, 6.0])
    assert not figures._wants_log([0.0, 1.0, 6.0])
    assert not figures._wants_log([0.0, 0.0])
    copy = tmp_path / "copy"
    shutil.copytree(full_folder, copy)
    document = json.loads((copy / "summary.json").read_text())
    document["schemes"]["reverb"]["power_sum_w"] = {"mean": 0.05, "low": -0.01, "high": 0.1}
    (copy / "summary.json").write_text(json.dumps(document))
    assert fig4_power_mrmse(copy).stat().st_size > 10_000


def test_feature_names_and_xi2_fall_back_to_the_manifest(full_folder, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(full_folder, copy)
    path = copy / "trajectories" / "reverb.npz"
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k.startswith("run_")}
    np.savez(path, **arrays)  # as a runner that stores only the run_<i>/... arrays
    episode = load_trajectory(copy, "reverb")
    assert episode["feature_names"] == ["position", "velocity"]
    np.testing.assert_array_equal(episode["xi2"], [0.01, 0.001])
    (copy / "manifest.json").unlink()
    episode = load_trajectory(copy, "reverb")
    assert episode["feature_names"] == ["feature 0", "feature 1"] and "xi2" not in episode
    assert fig5_uncertainty_evolution(copy).stat().st_size > 10_000
