"""The sweep figures: drawn from fake sweep folders (1-D, 2-D, 3-D grids, categorical values,
one scheme, no REVERB); valid PNGs, the right data on the axes, clear errors for bad files."""

from __future__ import annotations

import itertools
import json
import logging
import struct

import numpy as np
import pytest

from reverb_twin.core.schemes import display_name
from reverb_twin.reporting import sweep_figures as figures
from reverb_twin.reporting.sweep_figures import (
    draw_sweep_figures,
    load_sweep_summary,
    metrics_figure,
    pareto_figure,
    power_ratio_figure,
    power_ratios,
    save_sweep_figures,
)
from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.tables import write_table

FEATURES = ("position", "velocity")
METRICS = (
    "success_rate",
    "steps",
    "power_sum_w",
    "sensors_per_qi",
    *(f"mrmse_{f}" for f in FEATURES),
)
SCHEME_FACTOR = {
    "reverb": 1.0,
    "error": 30.0,
    "cost": 3.0,
    "traditional": 2.0,
    "perfect": 0.5,
}


def expected_mean(point: int, scheme: str, metric: str) -> float:
    """The fake summary's mean: distinct for every point, scheme and metric, and so is the
    ratio of two schemes' means at a point."""
    return (1 + point) * SCHEME_FACTOR[scheme] ** (1 + point / 10) * (1 + METRICS.index(metric))


def make_sweep(folder, grid: dict[str, list], schemes: list[str]):
    """A sweep folder in the shared format: sweep.json and summary.parquet, one row per point,
    scheme and metric, mean from :func:`expected_mean`, CI [0.8 mean, 1.25 mean]."""
    fields = list(grid)
    points = [
        dict(zip(fields, values, strict=True)) for values in itertools.product(*grid.values())
    ]
    manifest = {
        "format": 1,
        "kind": "sweep",
        "spec": {"grid": grid, "schemes": schemes, "runs": 50},
        "fields": fields,
        "points": [{"point": i, "overrides": o} for i, o in enumerate(points)],
        "completed": {},
        "policies": {},
    }
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "sweep.json").write_text(json.dumps(manifest))
    rows = [
        (i, overrides, scheme, metric)
        for i, overrides in enumerate(points)
        for scheme in schemes
        for metric in METRICS
    ]
    means = np.array([expected_mean(i, s, m) for i, _, s, m in rows])
    columns = {"point": np.array([r[0] for r in rows], dtype=np.int64)}
    for field in fields:
        values = [r[1][field] for r in rows]
        columns[field] = [json.dumps(v) for v in values] if isinstance(values[0], list) else values
    columns |= {
        "scheme": [r[2] for r in rows],
        "metric": [r[3] for r in rows],
        "mean": means,
        "low": 0.8 * means,
        "high": 1.25 * means,
        "n": np.full(len(rows), 50, dtype=np.int64),
    }
    write_table(folder / "summary.parquet", columns)
    return points


def draw(folder, notes=None):
    """The figures of a fake sweep folder's summary as it is: it has no point files to verify
    it against (:func:`draw_sweep_figures` refuses it, tested below)."""
    return save_sweep_figures(load_sweep_summary(folder), folder, notes)


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def assert_pngs(paths, names):
    assert sorted(p.name for p in paths) == sorted(names)
    for path in paths:
        assert path.parent.name == "figures"
        width, height = png_size(path)
        assert 300 <= width <= 5000 and 300 <= height <= 4000, (path.name, width, height)
    leftovers = [p.name for p in paths[0].parent.iterdir() if p.name not in names]
    assert not leftovers  # the atomic writes leave no temp files behind


def writable(summary: figures.SweepSummary) -> figures.SweepSummary:
    columns = {name: values.copy() for name, values in summary.columns.items()}
    return figures.SweepSummary(summary.path, summary.fields, columns)


def axes_by_ylabel(fig, start: str):
    (ax,) = [ax for ax in fig.axes if ax.get_ylabel().startswith(start)]
    return ax


def line(ax, scheme: str):
    (found,) = [ln for ln in ax.lines if ln.get_label() == display_name(scheme)]
    return found


# --- 1-D -------------------------------------------------------------------------------------
def test_a_1d_numeric_sweep_draws_each_metric_against_the_field(tmp_path):
    grid = {"network.noise_scale": [2.0, 0.5, 8.0, 1.0, 4.0]}  # not sorted: the axis sorts
    make_sweep(tmp_path, grid, ["traditional", "perfect"])
    paths = draw(tmp_path)
    assert_pngs(paths, ["pareto.png", "metrics.png"])

    fig = metrics_figure(load_sweep_summary(tmp_path))
    ax = axes_by_ylabel(fig, "steps per episode")
    order = np.argsort(grid["network.noise_scale"])
    for scheme in ("traditional", "perfect"):
        x, y = line(ax, scheme).get_data()
        np.testing.assert_array_equal(x, np.sort(grid["network.noise_scale"]))
        np.testing.assert_allclose(y, [expected_mean(p, scheme, "steps") for p in order])
    # Each scheme's band runs along its points' lower CI ends and back along the upper ones.
    for band, scheme in zip(ax.collections, ("traditional", "perfect"), strict=True):
        corners = band.get_paths()[0].vertices
        means = np.array([expected_mean(p, scheme, "steps") for p in order])
        for edge in (0.8 * means, 1.25 * means):
            assert np.isclose(edge[:, None], corners[None, :, 1]).any(axis=1).all()
        np.testing.assert_allclose(corners[:, 1].min(), 0.8 * means.min())
        np.testing.assert_allclose(corners[:, 1].max(), 1.25 * means.max())
    assert ax.get_xscale() == "log"  # 0.5 to 8 spans more than a decade
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == ["0.5", "1", "2", "4", "8"]
    ylabels = sorted(a.get_ylabel() for a in fig.axes if a.get_visible())
    assert len(ylabels) == 6  # steps, power, SAs per QI, two MRMSEs, success rate
    # The power means span more than a decade: a log axis.
    assert axes_by_ylabel(fig, "transmit power").get_yscale() == "log"


def test_a_1d_categorical_sweep_keeps_the_points_order(tmp_path):
    grid = {"channel.power_method": ["exact", "azari"]}
    make_sweep(tmp_path, grid, ["reverb"])
    assert_pngs(draw(tmp_path), ["pareto.png", "metrics.png"])
    ax = axes_by_ylabel(metrics_figure(load_sweep_summary(tmp_path)), "SAs per QI")
    x, y = line(ax, "reverb").get_data()
    np.testing.assert_array_equal(x, [0, 1])
    np.testing.assert_allclose(y, [expected_mean(p, "reverb", "sensors_per_qi") for p in (0, 1)])
    assert [t.get_text() for t in ax.get_xticklabels()] == ["exact", "azari"]
    assert ax.get_xscale() == ax.get_yscale() == "linear"  # y: 4 and 8, within a decade


def test_list_values_are_categories_shown_as_their_json_text(tmp_path):
    grid = {"twin.dt_requirement": [[0.01, 0.001], [0.1, 0.01]]}
    make_sweep(tmp_path, grid, ["reverb", "cost"])
    assert_pngs(draw(tmp_path), ["pareto.png", "metrics.png"])
    ax = axes_by_ylabel(metrics_figure(load_sweep_summary(tmp_path)), "MRMSE of velocity")
    assert [t.get_text() for t in ax.get_xticklabels()] == ["[0.01, 0.001]", "[0.1, 0.01]"]


# --- Pareto ----------------------------------------------------------------------------------
def test_the_pareto_view_plots_power_against_mrmse_per_feature_with_ci_bars(tmp_path):
    points = make_sweep(tmp_path, {"twin.max_sensors": [2, 5, 10]}, ["reverb", "error"])
    fig = pareto_figure(load_sweep_summary(tmp_path))
    assert [ax.get_xlabel() for ax in fig.axes] == [f"MRMSE of {f}" for f in FEATURES]
    for ax, feature in zip(fig.axes, FEATURES, strict=True):
        containers = {c.get_label(): c for c in ax.containers}
        assert set(containers) == {"REVERB", "Error-based"}
        for scheme in ("reverb", "error"):
            data, _, (xbars, ybars) = containers[display_name(scheme)]
            x, y = data.get_data()
            ids = range(len(points))
            np.testing.assert_allclose(
                x, [expected_mean(p, scheme, f"mrmse_{feature}") for p in ids]
            )
            np.testing.assert_allclose(y, [expected_mean(p, scheme, "power_sum_w") for p in ids])
            # Each vertical bar runs from the lower to the upper CI end of the power.
            for segment, mean in zip(ybars.get_segments(), y, strict=True):
                np.testing.assert_allclose(segment[:, 1], [0.8 * mean, 1.25 * mean])
            for segment, mean in zip(xbars.get_segments(), x, strict=True):
                np.testing.assert_allclose(segment[:, 0], [0.8 * mean, 1.25 * mean])
        assert ax.get_yscale() == "log"  # Error-based spends over 30x what REVERB does
    assert fig.legends and [t.get_text() for t in fig.legends[0].get_texts()] == [
        "REVERB",
        "Error-based",
    ]


def test_a_lower_ci_end_at_or_below_zero_stays_on_a_log_axis(tmp_path):
    make_sweep(tmp_path, {"twin.max_sensors": [2, 5, 10]}, ["reverb", "error"])
    summary = writable(load_sweep_summary(tmp_path))
    summary.columns["low"][:] = -1.0
    ax = pareto_figure(summary).axes[0]
    _, _, (_, ybars) = ax.containers[0]
    assert all(segment[0, 1] > 0 for segment in ybars.get_segments())


# --- 2-D -------------------------------------------------------------------------------------
GRID_2D = {"channel.path_loss_exponent": [2.0, 3.0, 2.5], "twin.max_sensors": [2, 10]}


def test_a_2d_sweep_draws_a_power_ratio_heatmap_per_baseline(tmp_path):
    points = make_sweep(tmp_path, GRID_2D, ["reverb", "error", "cost"])
    paths = draw(tmp_path)
    assert_pngs(paths, ["pareto.png", "power_ratio_error.png", "power_ratio_cost.png"])
    summary = load_sweep_summary(tmp_path)
    x_axis, y_axis, ratio = power_ratios(summary, "error")
    assert x_axis.values == (2.0, 2.5, 3.0) and y_axis.values == (2, 10)
    # Brute force: each point's baseline power over REVERB's, at its pair of values.
    for i, point in enumerate(points):
        expected = expected_mean(i, "error", "power_sum_w") / expected_mean(
            i, "reverb", "power_sum_w"
        )
        j, k = (
            y_axis.values.index(point["twin.max_sensors"]),
            x_axis.values.index(point["channel.path_loss_exponent"]),
        )
        assert ratio[j, k] == pytest.approx(expected)
    fig = power_ratio_figure(summary, "error")
    ax = fig.axes[0]
    np.testing.assert_allclose(ax.images[0].get_array(), ratio)
    assert sorted(t.get_text() for t in ax.texts) == sorted(f"{r:.3g}" for r in ratio.ravel())
    assert [t.get_text() for t in ax.get_xticklabels()] == ["2", "2.5", "3"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["2", "10"]


def test_a_missing_pair_is_marked_and_reverb_at_zero_watts_is_inf(tmp_path):
    make_sweep(tmp_path, GRID_2D, ["reverb", "error"])
    summary = writable(load_sweep_summary(tmp_path))
    c = summary.columns
    reverb_power = (c["scheme"] == "reverb") & (c["metric"] == "power_sum_w")
    c["mean"][reverb_power & (c["point"] == 0)] = 0.0
    keep = ~((c["point"] == 1) & (c["scheme"] == "error"))
    summary = figures.SweepSummary(summary.path, summary.fields, {k: v[keep] for k, v in c.items()})
    _, _, ratio = power_ratios(summary, "error")
    assert np.isinf(ratio[0, 0]) and np.isnan(ratio[1, 0])  # point 1: exponent 2.0, C = 10
    texts = [t.get_text() for t in power_ratio_figure(summary, "error").axes[0].texts]
    assert texts.count("inf") == 1 and texts.count("n/a") == 1


def test_a_2d_sweep_without_reverb_skips_the_heatmaps_with_a_note(tmp_path, caplog):
    make_sweep(tmp_path, GRID_2D, ["error", "cost"])
    notes: list[str] = []
    with caplog.at_level(logging.WARNING, logger=figures.__name__):
        assert_pngs(draw(tmp_path, notes), ["pareto.png"])
    assert notes == [
        "power ratio heatmaps skipped: the sweep has no 'reverb' scheme (schemes: error, cost)"
    ]
    assert notes[0] in caplog.text


def test_a_2d_sweep_of_reverb_alone_has_no_baseline_to_compare(tmp_path, caplog):
    make_sweep(tmp_path, GRID_2D, ["reverb"])
    with caplog.at_level(logging.WARNING, logger=figures.__name__):
        assert_pngs(draw(tmp_path), ["pareto.png"])
    assert "it has no baseline scheme (schemes: reverb)" in caplog.text


# --- 3-D -------------------------------------------------------------------------------------
def test_a_3d_sweep_draws_the_pareto_view_only(tmp_path):
    grid = {**GRID_2D, "network.noise_scale": [1.0, 2.0]}
    points = make_sweep(tmp_path, grid, ["reverb", "error"])
    assert_pngs(draw(tmp_path), ["pareto.png"])
    ax = pareto_figure(load_sweep_summary(tmp_path)).axes[0]
    assert len(ax.containers[0].lines[0].get_xdata()) == len(points) == 12


# --- errors ----------------------------------------------------------------------------------
def test_a_missing_or_damaged_summary_names_the_file(tmp_path):
    make_sweep(tmp_path, {"twin.max_sensors": [2, 5]}, ["reverb"])
    summary = tmp_path / "summary.parquet"
    summary.write_bytes(b"not parquet")
    with pytest.raises(ResultsDamagedError, match=rf"{summary}.* is damaged"):
        draw(tmp_path)
    summary.unlink()
    with pytest.raises(ResultsDamagedError, match=rf"{summary}.* is missing"):
        draw(tmp_path)
    write_table(summary, {"point": np.arange(2), "scheme": ["reverb"] * 2})
    with pytest.raises(ResultsDamagedError, match=r"lacks the columns \['metric', 'mean'"):
        draw(tmp_path)
    assert not (tmp_path / "figures").exists()


def test_a_missing_or_damaged_sweep_json_names_the_file(tmp_path):
    make_sweep(tmp_path, {"twin.max_sensors": [2, 5]}, ["reverb"])
    manifest = tmp_path / "sweep.json"
    manifest.write_text("{")
    with pytest.raises(ResultsDamagedError, match=rf"{manifest} is damaged"):
        draw(tmp_path)
    manifest.write_text(json.dumps({"format": 1}))
    with pytest.raises(ResultsDamagedError, match=rf"{manifest} lacks 'fields'"):
        draw(tmp_path)
    manifest.unlink()
    with pytest.raises(ResultsDamagedError, match=rf"{manifest} is missing"):
        draw(tmp_path)


def test_a_folder_without_its_point_files_is_refused(tmp_path):
    make_sweep(tmp_path, {"twin.max_sensors": [2, 5]}, ["reverb"])
    manifest = json.loads((tmp_path / "sweep.json").read_text())
    manifest["spec"] |= {"seeds": [0], "eval_seed": 1000, "controller": "train"}
    (tmp_path / "sweep.json").write_text(json.dumps(manifest))
    point = tmp_path / "points" / "0.parquet"
    with pytest.raises(ResultsDamagedError, match=rf"{point}: point 0 is not finished"):
        draw_sweep_figures(tmp_path)
    manifest["completed"] = {"0": {"file": "points/0.parquet", "sha256": "0" * 64, "rows": 50}}
    (tmp_path / "sweep.json").write_text(json.dumps(manifest))
    with pytest.raises(ResultsDamagedError, match=rf"^{point} is missing$"):
        draw_sweep_figures(tmp_path)
    assert not (tmp_path / "figures").exists()


def test_the_errors_are_value_errors_for_the_cli():
    assert issubclass(ResultsDamagedError, ValueError)
