"""evaluate_controller (and its deprecated name evaluate), compare_schemes and comparison_table."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin import cli
from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.loading import load_config
from reverb_twin.simulation import montecarlo
from reverb_twin.simulation.montecarlo import run_monte_carlo
from reverb_twin.studies.evaluation import (
    compare_schemes,
    comparison_table,
    evaluate_controller,
    print_evaluation,
)


def _heuristic(scheme: str) -> EnergyPumpingController:
    return EnergyPumpingController(scheme, load_config())


def test_compare_schemes_equals_one_evaluation_per_scheme():
    summaries = compare_schemes(("cost", "error"), _heuristic, load_config(), runs=6, seed=3)
    assert list(summaries) == ["cost", "error"]
    for scheme, summary in summaries.items():
        alone = evaluate_controller(
            scheme, _heuristic(scheme), load_config(), 6, seed=3, progress=False
        )
        assert summary == alone
        rows = run_monte_carlo(scheme, _heuristic(scheme), load_config(), 6, seed=3, progress=False)
        power = np.mean([r["power_sum_w"] for r in rows.rows])
        assert summary["power_sum_w"]["mean"] == pytest.approx(power)
    assert summaries["error"]["power_sum_w"]["mean"] > summaries["cost"]["power_sum_w"]["mean"]


def test_print_evaluation_prints_and_returns_evaluate_controller_s_summary(capsys):
    """Its keyword arguments past the seed are evaluate_controller's (chunk_runs included)."""
    config = load_config()
    want = evaluate_controller(
        "cost", _heuristic("cost"), config, 4, seed=3, progress=False, chunk_runs=2
    )
    got = print_evaluation(
        "cost", _heuristic("cost"), config, 4, seed=3, progress=False, chunk_runs=2
    )
    assert got == want
    out = capsys.readouterr().out
    assert out.startswith("cost: 4 episodes, seed 3, ")
    assert "steps" in out.lower() and "[95% CI" in out
    with pytest.raises(TypeError, match="chunk"):
        print_evaluation("cost", _heuristic("cost"), config, 4, chunks=2)


def test_evaluate_is_a_deprecated_name_of_evaluate_controller():
    from reverb_twin.studies import evaluation

    with pytest.warns(DeprecationWarning, match="use evaluate_controller"):
        assert evaluation.evaluate is evaluate_controller
    with pytest.raises(AttributeError, match="no attribute 'evaluat'"):
        _ = evaluation.evaluat


def test_comparison_table_has_one_row_per_scheme_with_the_means():
    summaries = compare_schemes(("reverb", "perfect"), _heuristic, load_config(), runs=4)
    lines = comparison_table(summaries).splitlines()
    assert lines[0].split()[:2] == ["scheme", "steps"]
    assert [line.split()[0] for line in lines[1:]] == ["reverb", "perfect"]
    steps = float(lines[1].split()[1])
    assert steps == pytest.approx(summaries["reverb"]["steps"]["mean"], abs=0.05)


@pytest.mark.slow
def test_cli_evaluate_on_two_workers_prints_what_one_prints(monkeypatch, capsys):
    monkeypatch.setattr(montecarlo, "CHUNK_RUNS", 8)  # three chunks
    args = ["evaluate", "--scheme", "cost", "--policy", "heuristic", "--episodes", "20"]
    args += ["--quiet", "--set", "plant.max_episode_steps=60"]
    printed = []
    for workers in ("1", "2"):
        assert cli.main([*args, "--workers", workers]) == 0
        printed.append(capsys.readouterr().out)
    assert printed[0] == printed[1]
    assert "20 episodes" in printed[0] and "transmit power sum" in printed[0]
