"""The optimality gap: REVERB's runs scored against the exact minimum-power schedule and the
energy scheduler on their own QIs (shadow scheduling), its episode columns, the report's section
and its figure, against literal loops that schedule each recorded QI again by hand."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest

from conftest import EXACT_MODEL
from fake_results import rewrite_episodes
from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.loading import load_config
from reverb_twin.core.radio.sensors import network_from_config
from reverb_twin.core.scheduling.energy import energy_schedule
from reverb_twin.core.scheduling.optimal import optimal_schedule
from reverb_twin.core.twin import DigitalTwin
from reverb_twin.reporting import figures, report
from reverb_twin.reporting.markdown import g
from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.tables import read_table
from reverb_twin.simulation.backends import make_backend
from reverb_twin.simulation.montecarlo import run_monte_carlo
from reverb_twin.stats.columns import SHADOW_SCHEMES, episode_columns, shadow_columns
from reverb_twin.studies import reproduce

RUNS = 6
# 0.2's exact-model scenario, where these runs hold QIs on which Algorithm 1 spends more than
# optimal (under the default's drag the same six runs hold none, so the check would be vacuous).


def _controller(config):
    """Asks eta = 3e4 on (almost) every QI: many QIs need SAs, and Algorithm 1 is often not
    at optimal's power there."""
    return EnergyPumpingController("reverb", config, eta_near_goal=3e4, near_goal=-1.0)


def _run(config, **kwargs):
    kwargs.setdefault("record", range(RUNS))
    kwargs.setdefault("shadow", SHADOW_SCHEMES)
    return run_monte_carlo(
        "reverb", _controller(config), config, RUNS, seed=3, progress=False, **kwargs
    )


def _limited():
    """A power limit that leaves 12 of the M SAs schedulable."""
    config = load_config(EXACT_MODEL)
    power = DigitalTwin(config).sensor_power
    return config.with_overrides({"channel.max_power_w": float(np.sort(power)[11])})


@pytest.fixture(scope="module", params=["no limit", "power limit"])
def case(request):
    config = load_config(EXACT_MODEL) if request.param == "no limit" else _limited()
    return config, _run(config)


class ByHand:
    """Each shadow scheduler called directly on one QI, on the network of the SAs within the
    config's power limit: its power, whether it meets xi_bar^2, and the SAs it chose."""

    def __init__(self, config) -> None:
        self.weight = config.twin.energy_weight
        self.power = DigitalTwin(config).sensor_power
        self.index = np.flatnonzero(self.power <= (config.channel.max_power_w or np.inf))
        network = network_from_config(config).with_power(self.power)
        self.network = network.subset(self.index)
        self.c = min(config.twin.max_sensors, len(self.index))

    def __call__(self, prior: np.ndarray, xi2_bar: np.ndarray) -> dict[str, tuple]:
        args = (prior[None], self.network, xi2_bar[None], self.c)
        out = {}
        for name, schedule in (
            ("optimal", optimal_schedule(*args)),
            ("energy", energy_schedule(*args, weight=self.weight)),
        ):
            chosen = self.index[schedule.mask[0]]
            met = bool(np.all(np.diag(schedule.posterior[0]) <= xi2_bar))
            out[name] = (float(self.power[chosen].sum()), met, sorted(chosen.tolist()))
        return out


def test_shadow_columns_equal_scheduling_each_recorded_qi_by_hand(case):
    config, result = case
    by_hand = ByHand(config)
    assert list(result.columns) == episode_columns(["position", "velocity"], SHADOW_SCHEMES)
    for run, trace in result.trajectories.items():
        row = result.rows[run]
        sums = {
            f"shadow_{s}_{part}": 0.0 for s in SHADOW_SCHEMES for part in ("power_sum_w", "met_qis")
        }
        gap = {
            c: {k: 0 for k in ("both", "equal", "sending", "sending_equal", "mine", "best")}
            | {"max_w": [], "ratio": []}
            for c in ("own", "energy")
        }
        for t in range(len(trace["power"])):
            qi = by_hand(trace["prior_cov"][t], trace["xi2_bar"][t])
            for s, (power, met, chosen) in qi.items():
                sums[f"shadow_{s}_power_sum_w"] += power
                sums[f"shadow_{s}_met_qis"] += met
                assert trace[f"shadow_{s}_power"][t] == pytest.approx(power, rel=1e-12, abs=0)
                assert trace[f"shadow_{s}_met"][t] == met
                order = trace[f"shadow_{s}_order"][t]
                assert sorted(order[order >= 0].tolist()) == chosen
            best, best_met = qi["optimal"][:2]
            own = (float(trace["power"][t]), bool(trace["requirement_met"][t]))
            for c, (mine, mine_met) in (("own", own), ("energy", qi["energy"][:2])):
                if not (mine_met and best_met):
                    continue
                tally = gap[c]
                tally["both"] += 1
                equal = abs(mine - best) <= 1e-9 * abs(best)
                tally["equal"] += equal
                tally["mine"] += mine
                tally["best"] += best
                tally["max_w"].append(mine - best)
                if best > 0:
                    tally["ratio"].append(mine / best)
                    tally["sending"] += 1
                    tally["sending_equal"] += equal
        for column, value in sums.items():
            assert row[column] == pytest.approx(value, rel=1e-12, abs=1e-18), (run, column)
        for c, tally in gap.items():
            assert row[f"gap_{c}_both_met_qis"] == tally["both"]
            assert row[f"gap_{c}_equal_qis"] == tally["equal"]
            assert row[f"gap_{c}_transmit_qis"] == tally["sending"]
            assert row[f"gap_{c}_transmit_equal_qis"] == tally["sending_equal"]
            assert row[f"gap_{c}_power_w"] == pytest.approx(tally["mine"], rel=1e-12, abs=1e-18)
            assert row[f"gap_{c}_optimal_power_w"] == pytest.approx(
                tally["best"], rel=1e-12, abs=1e-18
            )
            assert row[f"gap_{c}_max_w"] == pytest.approx(
                max(tally["max_w"], default=0.0), rel=1e-12
            )
            assert row[f"gap_{c}_max_ratio"] == pytest.approx(
                max(tally["ratio"], default=1.0), rel=1e-12
            )


def test_the_run_scheduler_choice_is_recorded_per_qi(case):
    config, result = case
    power = DigitalTwin(config).sensor_power
    measures = network_from_config(config).measures
    for trace in result.trajectories.values():
        order = trace["order"]
        assert order.shape == (len(trace["power"]), config.twin.max_sensors)
        chosen = order >= 0
        # Algorithm 1's order of choice: the mask's SAs, each once, then -1 padding.
        assert np.array_equal(chosen.sum(axis=1), trace["mask"].sum(axis=1))
        assert np.all(np.sort(chosen, axis=1)[:, ::-1] == chosen)
        for t in range(len(order)):
            assert sorted(order[t][chosen[t]]) == np.flatnonzero(trace["mask"][t]).tolist()
        np.testing.assert_array_equal(trace["order_power"][chosen], power[order[chosen]])
        assert np.isnan(trace["order_power"][~chosen]).all()
        np.testing.assert_allclose(
            np.nansum(trace["order_power"], axis=1), trace["power"], rtol=1e-12
        )
        assert measures[order[chosen]].any(axis=1).all()  # every chosen SA reads some feature


def test_optimal_never_spends_more_where_both_meet_the_requirement(case):
    _, result = case
    cols = result.columns
    assert (cols["gap_own_max_w"] >= 0).all() and (cols["gap_own_max_ratio"] >= 1 - 1e-12).all()
    assert (cols["gap_energy_max_w"] >= 0).all()
    for trace in result.trajectories.values():
        both = trace["requirement_met"] & trace["shadow_optimal_met"]
        assert both.any()
        assert np.all(trace["shadow_optimal_power"][both] <= trace["power"][both] * (1 + 1e-12))
        # optimal meets xi_bar wherever any set of C schedulable SAs can, Algorithm 1's included
        assert not np.any(trace["requirement_met"] & ~trace["shadow_optimal_met"])
    # Not a vacuous comparison: Algorithm 1 spends more than optimal on some QIs.
    assert cols["gap_own_equal_qis"].sum() < cols["gap_own_both_met_qis"].sum()


def test_scoring_against_shadows_changes_nothing_of_the_run():
    config = load_config(EXACT_MODEL)
    shadowed = _run(config, record=(1, 4))
    plain = _run(config, record=(1, 4), shadow=())
    assert list(plain.columns) == episode_columns(["position", "velocity"])
    for name, column in plain.columns.items():
        assert np.array_equal(shadowed.columns[name], column), name
    for run, trace in plain.trajectories.items():
        assert set(trace) < set(shadowed.trajectories[run])
        for key, value in trace.items():
            assert np.array_equal(shadowed.trajectories[run][key], value, equal_nan=True), key


def _assert_same(a, b, exact: bool) -> None:
    assert a.columns.keys() == b.columns.keys()
    pairs = [(name, a.columns[name], b.columns[name]) for name in a.columns]
    for run, trace in a.trajectories.items():
        pairs += [((run, key), value, b.trajectories[run][key]) for key, value in trace.items()]
    for name, x, y in pairs:
        if exact or x.dtype.kind != "f":
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name
        else:  # batched linear algebra rounds differently in batches of another size
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-15, err_msg=str(name))


@pytest.mark.slow
def test_chunks_and_two_workers_give_the_result_of_one_batch():
    config = load_config(EXACT_MODEL).with_overrides({"plant.max_episode_steps": 60})
    whole = _run(config, record=(0, 5))
    chunked = _run(config, record=(0, 5), chunk_runs=2)
    backend = make_backend("local", workers=2)
    try:
        spread = _run(config, record=(0, 5), chunk_runs=2, backend=backend)
    finally:
        backend.close()
    _assert_same(chunked, whole, exact=False)
    _assert_same(spread, chunked, exact=True)  # the same chunks on any backend: bit for bit


def test_bad_shadows_are_refused():
    config = load_config(EXACT_MODEL)
    with pytest.raises(ValueError, match=r"shadow = \('reverb',\) is out of range: allowed"):
        _run(config, shadow=("reverb",))
    with pytest.raises(ValueError, match=r"shadow = \('optimal', 'x'\) is out of range"):
        _run(config, shadow=("optimal", "x"))
    controller = EnergyPumpingController("perfect", config)
    with pytest.raises(ValueError, match="needs a scheme whose twin plans with the EKF prior"):
        run_monte_carlo("perfect", controller, config, 2, progress=False, shadow=("optimal",))


def test_a_shadow_without_optimal_has_no_gap_columns():
    columns = _run(load_config(EXACT_MODEL), shadow=("energy",), record=()).columns
    assert [c for c in columns if c.startswith(("shadow_", "gap_"))] == shadow_columns(("energy",))
    assert shadow_columns(("energy",)) == ["shadow_energy_power_sum_w", "shadow_energy_met_qis"]


# --------------------------------------------------------------------------------------------
# reproduce: the report's section and the figure
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    # The shipped policies: under the default network the heuristic's eta is met by the prior
    # on every QI, so its REVERB schedules nobody and the gap and Fig. 5 would be empty. 50 runs:
    # the shipped REVERB transmits on a both-met QI where Optimal transmits too on about 0.3%
    # of its QIs (278 of 109112 in docs/results), none of them in its first 8 runs.
    return reproduce.reproduce(
        tmp_path_factory.mktemp("gap"),
        runs=50,
        schemes=["reverb", "perfect"],
        controller="shipped",
        progress=False,
        log=lambda _: None,
    )


def _tables(text: str) -> list[dict[str, list[str]]]:
    """The Markdown tables of ``text`` in order, each as {first cell: the other cells}."""
    tables, rows = [], None
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            cells = [cell.strip() for cell in line.strip("|").split("|")]
            if rows is None:
                rows = {}
            elif not set(cells[0]) <= {"-"}:
                rows[cells[0]] = cells[1:]
        elif rows is not None:
            tables.append(rows)
            rows = None
    return tables


@pytest.mark.slow
def test_the_report_gap_section_equals_the_episode_columns(folder):
    text = (folder / "report.md").read_text()
    section = text[text.index("## Optimality gap (REVERB's runs)") : text.index("## Figures")]
    table = read_table(folder / "episodes" / "reverb.parquet")
    qis = table["steps"].sum()
    assert f"REVERB's 50 runs ({qis} QIs" in section
    own_met = int(np.rint(table["requirement_share"] * table["steps"]).sum())
    first, second = _tables(section)
    for label, power, met in (
        ("Algorithm 1 (REVERB)", table["power_sum_w"], own_met),
        (
            "Optimal (shadow)",
            table["shadow_optimal_power_sum_w"],
            table["shadow_optimal_met_qis"].sum(),
        ),
        (
            "Energy-weighted (shadow)",
            table["shadow_energy_power_sum_w"],
            table["shadow_energy_met_qis"].sum(),
        ),
    ):
        assert first[label] == [g(power.mean()), g(power.sum() / qis), f"{met} ({met / qis:.1%})"]
    for label, c in (("Algorithm 1 (REVERB)", "own"), ("Energy-weighted", "energy")):
        both, equal = table[f"gap_{c}_both_met_qis"].sum(), table[f"gap_{c}_equal_qis"].sum()
        sending = table[f"gap_{c}_transmit_qis"].sum()
        assert sending > 0  # optimal transmits on some QIs: the gap is not vacuous
        at_best = table[f"gap_{c}_transmit_equal_qis"].sum()
        mine, best = table[f"gap_{c}_power_w"].sum(), table[f"gap_{c}_optimal_power_w"].sum()
        assert second[label] == [
            f"{both} ({both / qis:.1%})",
            f"{equal} ({equal / both:.1%})",
            f"{at_best} ({at_best / sending:.1%}) of {sending}",
            g(mine / both),
            g(best / both),
            g(mine / best),
            g(table[f"gap_{c}_max_w"].max()),
            g(table[f"gap_{c}_max_ratio"].max()),
        ]
    assert "](fig_optimality_gap.png)" in text


@pytest.mark.slow
def test_the_gap_figure_draws_every_recorded_qi(folder):
    fig = figures.optimality_gap_figure(folder)
    runs = figures.trajectory_runs(folder, "reverb")
    assert runs == list(range(reproduce.GAP_RUNS))  # reproduce keeps GAP_RUNS of its 50 runs
    episodes = [figures.load_trajectory(folder, "reverb", r) for r in runs]
    optimal = np.concatenate([e["shadow_optimal_power"] for e in episodes])
    for ax, key in zip(fig.axes, ("power", "shadow_energy_power"), strict=True):
        mine = np.concatenate([e[key] for e in episodes])
        drawn = np.concatenate([c.get_offsets() for c in ax.collections])
        assert len(drawn) == len(optimal)
        expected = np.column_stack([optimal, mine])
        assert sorted(map(tuple, drawn)) == sorted(map(tuple, expected))
        (line,) = ax.get_lines()
        assert np.array_equal(line.get_xdata(), line.get_ydata())  # y = x
    assert (folder / figures.FIG_OPTIMALITY_GAP).is_file()


def _marks(order: np.ndarray) -> list[tuple[float, float]]:
    """(QI, SA index) of every SA in an (T, C) order, -1 padded: where Fig. 5 marks it."""
    qi, slot = np.nonzero(order >= 0)
    return sorted(zip((qi + 1.0).tolist(), order[qi, slot].astype(float).tolist(), strict=True))


@pytest.mark.slow
def test_fig5_marks_the_chosen_sas_and_optimal_choice_on_the_same_qi(folder):
    episode = figures.load_trajectory(folder, "reverb", 0)
    assert episode["sensor_measures"].shape == (load_config(EXACT_MODEL).network.n_sensors, 2)
    assert (episode["order"] >= 0).any() and (episode["shadow_optimal_order"] >= 0).any()
    marks = figures.uncertainty_figure(folder).axes[-1].collections
    own = np.concatenate([c.get_offsets() for c in marks[:-1]])
    assert sorted(map(tuple, own.tolist())) == _marks(episode["order"])
    shadow = marks[-1].get_offsets().tolist()
    assert sorted(map(tuple, shadow)) == _marks(episode["shadow_optimal_order"])


@pytest.mark.slow
def test_only_the_shadowed_scheme_has_gap_columns(folder):
    assert "shadow_optimal_power_sum_w" not in read_table(folder / "episodes" / "perfect.parquet")
    assert re.search(r"## Optimality gap \(Perfect", (folder / "report.md").read_text()) is None


@pytest.mark.slow
@pytest.mark.parametrize(
    "edit",
    [
        lambda c: {k: v for k, v in c.items() if k != "gap_own_max_w"},  # a gap column lost
        lambda c: {k: v for k, v in c.items() if not k.startswith("gap_energy_")},
        lambda c: dict(reversed(list(c.items()))),  # every column, out of order
    ],
    ids=["a column missing", "a comparison missing", "reordered"],
)
def test_a_garbled_shadowed_table_is_refused_naming_it(folder, tmp_path, edit):
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    path = rewrite_episodes(copy, "reverb", edit)
    with pytest.raises(ResultsDamagedError, match=re.escape(f"{path} has columns")):
        report.write_outputs(copy, log=lambda _: None)
