"""Whether the calibrated baseline figures still hold under the model mismatch (issue 17).

    .venv/bin/python docs/calibration/mismatch_baselines.py

The calibration (report.md, section 1) fitted the sensing parameters to four of the paper's
baseline figures under one fixed controller, 0.1's Perfect policy shown each scheme's state part.
This scores the same four figures at the same fitted parameters, with the same controller and
runs, under configs/exact-model.toml (the scenario they were fitted in) and under the default
(with the drag), and also the per-QI figures the sums are made of. Writes mismatch_baselines.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reverb_twin.agents.resolver import read_policy, resolve_controller, source_named
from reverb_twin.core.loading import load_config
from reverb_twin.studies.evaluation import evaluate_controller

HERE = Path(__file__).parent
SCENARIOS = {
    "exact model (0.2)": HERE.parent.parent / "configs" / "exact-model.toml",
    "mismatch (default)": None,
}
RUNS, SEED = 200, 1000
PAPER = {"perfect steps": 74.0, "error W": 5.98, "trad steps / perfect": 143 / 74, "trad W": 5.4}
PAPER |= {"error W per QI": 5.98 / 74, "trad W per QI": 5.4 / 143}


def figures(config) -> dict[str, float]:
    source = source_named("perfect-policy", HERE / "perfect-policy-0.1.zip")
    mean = {}
    for scheme in ("perfect", "error", "traditional"):
        controller = resolve_controller(
            source, scheme, config, read_policy(source, config.plant.name, scheme)
        )
        summary = evaluate_controller(scheme, controller, config, RUNS, seed=SEED, progress=False)
        mean[scheme] = {k: v["mean"] for k, v in summary.items() if isinstance(v, dict)}
    p, e, t = mean["perfect"], mean["error"], mean["traditional"]
    return {
        "perfect steps": p["steps"],
        "error W": e["power_sum_w"],
        "trad steps / perfect": t["steps"] / p["steps"],
        "trad W": t["power_sum_w"],
        "error W per QI": e["power_sum_w"] / e["steps"],
        "trad W per QI": t["power_sum_w"] / t["steps"],
    }


def main() -> None:
    results = {name: figures(load_config(path)) for name, path in SCENARIOS.items()}
    header = " | ".join(f"{name} | log(fit / paper)" for name in results)
    lines = [
        "# The calibrated baseline figures under the mismatch",
        "",
        "Written by `mismatch_baselines.py`: 0.1's Perfect policy on each scheme's state part,",
        f"{RUNS} runs per scheme (seed {SEED}), at the calibrated parameters of paper.toml.",
        "The first four rows are the calibration's targets; the last two, the power per QI that",
        "the sums are made of.",
        "",
        f"| figure | paper | {header} |",
        "|---|---:|" + "---:|---:|" * len(results),
    ]
    for figure, paper in PAPER.items():
        cells = " | ".join(
            f"{r[figure]:.4g} | {np.log(r[figure] / paper):+.3f}" for r in results.values()
        )
        lines.append(f"| {figure} | {paper:.4g} | {cells} |")
    (HERE / "mismatch_baselines.md").write_text("\n".join([*lines, ""]))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
