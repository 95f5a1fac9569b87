"""The fixed-eta ablation's Pareto front, figure, table and report section."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fake_results import make_fake_results
from reverb_twin.reporting import ablation, report
from reverb_twin.results.summaries import read_summary

FIXED = ("reverb-eta-min", "reverb-eta-1e3", "reverb-eta-1e4", "reverb-eta-max")
# scheme -> (steps mean, steps std, success, power [W], rmse pos, rmse vel), as fake_results's
PROFILES = {
    "reverb-eta-min": (100.0, 2.0, 1.0, 0.2, 0.03, 0.004),
    "reverb-eta-1e3": (85.0, 2.0, 1.0, 0.6, 0.022, 0.003),
    "reverb-eta-1e4": (90.0, 2.0, 1.0, 5.0, 0.03, 0.004),  # dominated by eta = 1e3
    "reverb-eta-max": (74.0, 2.0, 1.0, 8.0, 0.01, 0.001),
}
BEATEN = {**PROFILES, "reverb-eta-1e3": (60.0, 2.0, 1.0, 0.3, 0.01, 0.001)}  # beats learned


def brute_front(points: np.ndarray) -> np.ndarray:
    """The definition, pair by pair: no other point is <= on both and < on one."""
    n = len(points)
    return np.array(
        [
            not any(
                (points[j] <= points[i]).all() and (points[j] < points[i]).any()
                for j in range(n)
                if j != i
            )
            for i in range(n)
        ],
        dtype=bool,
    )


@pytest.mark.parametrize("seed", range(40))
def test_the_front_is_the_brute_force_one(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 30))
    # a coarse grid gives ties in x, in y and whole equal points
    points = rng.integers(0, 6, (n, 2)).astype(float) if seed % 2 else rng.random((n, 2))
    np.testing.assert_array_equal(ablation.pareto_front(points), brute_front(points))


def test_the_front_of_small_cases_and_bad_input():
    front = ablation.pareto_front
    assert front(np.array([[1.0, 1.0], [1.0, 1.0]])).tolist() == [True, True]  # equal points
    assert front(np.array([[1.0, 2.0], [1.0, 1.0]])).tolist() == [False, True]
    assert front(np.array([[0.0, 3.0], [1.0, 2.0], [2.0, 1.0], [2.0, 2.0]])).tolist() == [
        True,
        True,
        True,
        False,
    ]
    assert front(np.empty((0, 2))).tolist() == []
    with pytest.raises(ValueError, match=r"points must have shape \(N, 2\), got \(3,\)"):
        front(np.ones(3))


def _folder(tmp_path, profiles, schemes=("reverb", "perfect", *FIXED)):
    folder = make_fake_results(
        tmp_path,
        np.random.default_rng(4),
        schemes=schemes,
        runs=30,
        profiles=profiles,
        state_space=False,
    )
    report.write_outputs(folder, log=lambda _: None)
    return folder


def _table(text: str) -> list[list[str]]:
    section = text.split("## Ablation: learned eta against fixed eta", 1)[1].split("\n## ")[0]
    rows = [line for line in section.splitlines() if line.startswith("| ")]
    return [[c.strip() for c in row.strip("|").split("|")] for row in rows[1:]]


def test_the_report_has_the_section_the_table_and_the_figure(tmp_path):
    folder = _folder(tmp_path, PROFILES)
    assert (folder / ablation.FIG_ABLATION).stat().st_size > 10_000
    text = (folder / report.REPORT).read_text()
    caption = "Ablation: power against QIs and MRMSE, the fixed-eta Pareto front"
    assert f"![{caption}]({ablation.FIG_ABLATION})" in text
    assert "In power against QIs to the goal learned-eta REVERB reaches the fixed-eta front" in text
    rows = {row[0]: row for row in _table(text)}
    assert list(rows) == [
        "REVERB",
        "REVERB, eta = eta_min",
        "REVERB, eta = 1e3",
        "REVERB, eta = 1e4",
        "REVERB, eta = eta_max",
    ]
    assert [rows[name][1] for name in rows] == ["learned", "1", "1e3", "1e4", "1e6"]
    # the front columns against the brute-force fronts of the summary's means
    summary = read_summary(folder)
    for column, metric in enumerate(("steps", "mrmse_position", "mrmse_velocity"), start=7):
        xy = np.array(
            [(summary[s]["power_sum_w"]["mean"], summary[s][metric]["mean"]) for s in FIXED]
        )
        expected = ["yes" if on else "no" for on in brute_front(xy)]
        assert [rows[n][column] for n in list(rows)[1:]] == expected, metric
    assert rows["REVERB, eta = 1e4"][7:] == ["no", "no", "no"]
    assert rows["REVERB"][7:] == ["reaches it"] * 3
    assert "Against REVERB, eta = eta_min (eta = 1): learned REVERB needs" in text
    assert "Against REVERB, eta = eta_max (eta = 1e6): learned REVERB needs" in text
    steps = summary["reverb"]["steps"]["mean"]
    reference = summary["reverb-eta-min"]["steps"]["mean"]
    assert f"({abs(steps - reference) / reference:.1%} fewer)" in text


def test_a_learned_eta_that_misses_the_front_is_said_so_with_the_numbers(tmp_path):
    text = (_folder(tmp_path, BEATEN) / report.REPORT).read_text()
    summary = read_summary(tmp_path / "results")
    beaten = summary["reverb-eta-1e3"]
    assert (
        "In power against QIs to the goal learned-eta REVERB does **not** reach the fixed-eta "
        f"front: at {summary['reverb']['power_sum_w']['mean']:.3g} W and "
        f"{summary['reverb']['steps']['mean']:.3g} QIs it is dominated by eta = 1e3 at "
        f"{beaten['power_sum_w']['mean']:.3g} W and {beaten['steps']['mean']:.3g} QIs (beyond "
        "the 95% CIs)."
    ) in text
    assert _table(text)[0][7:] == ["no (eta = 1e3)"] * 3


def test_without_fixed_eta_schemes_there_is_no_section_and_no_figure(tmp_path):
    folder = _folder(tmp_path, {}, schemes=("reverb", "perfect"))
    assert not (folder / ablation.FIG_ABLATION).exists()
    assert "Ablation" not in (folder / report.REPORT).read_text()
    with pytest.raises(ablation.MissingDataError, match="holds no fixed-eta scheme"):
        ablation.ablation_figure(folder)


def test_without_learned_reverb_the_section_says_so(tmp_path):
    folder = _folder(tmp_path, PROFILES, schemes=FIXED[:2])
    text = (folder / report.REPORT).read_text()
    assert "This folder holds no learned-eta REVERB (`reverb`) to compare." in text
    assert [row[1] for row in _table(text)] == ["1", "1e3"]
    assert (folder / ablation.FIG_ABLATION).is_file()


def test_the_section_is_registered_once():
    assert report.REPORT_SECTIONS.count(ablation.ABLATION_SECTION) == 1
    report.register_report_section(ablation.ABLATION_SECTION)
    assert report.REPORT_SECTIONS.count(ablation.ABLATION_SECTION) == 1


def test_dominance_beyond_the_cis():
    def point(power, steps, half):
        metrics = {
            "power_sum_w": {"mean": power, "low": power - half, "high": power + half},
            "steps": {"mean": steps, "low": steps - half, "high": steps + half},
        }
        return ablation.Point("x", 1.0, metrics)

    for a, b in itertools.permutations([point(1, 1, 0.1), point(2, 2, 0.1), point(1.1, 1.1, 1)], 2):
        pa, pb = (a.at("power_sum_w"), a.at("steps")), (b.at("power_sum_w"), b.at("steps"))
        assert ablation.dominates(a, b, "steps") == (pa <= pb and pa != pb)
    assert ablation.beyond_cis(point(1, 1, 0.1), point(2, 2, 0.1), "steps")
    assert not ablation.beyond_cis(point(1.1, 1.1, 1), point(2, 2, 0.1), "steps")


def test_the_best_constant_is_the_highest_shaped_return_and_the_basis_is_named():
    def point(eta, shaped, **extra):
        metrics = {"shaped_return": {"mean": shaped, "low": shaped, "high": shaped}, **extra}
        return ablation.Point(f"reverb-eta-{eta:g}", eta, {"n_runs": 1000, **metrics})

    fixed = [point(1.0, 80.0), point(1e3, 90.0), point(1e6, 30.0)]
    assert ablation.best_constant(fixed).eta == 1e3
    assert ablation.best_constant([ablation.Point("x", 1.0, {"n_runs": 5})]) is None
    assert ablation.basis(fixed) == "mean and 95% CI over 1000 runs"
    seeded = [point(1.0, 80.0, n_seeds=5), point(1e3, 90.0, n_seeds=5)]
    assert ablation.basis(seeded) == "IQM and 95% CI across 5 training seeds"
