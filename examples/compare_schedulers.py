"""Compare every scheduler fairly on thousands of Monte Carlo runs, in seconds.

Each scheme runs the same R episodes (run r starts from the same state under every scheme and
draws its sensor noise from its own stream), driven by the same energy-pumping controller, so
differences come from the scheduling alone. Run it with:

    python examples/compare_schedulers.py --runs 5000
"""

from __future__ import annotations

import argparse
import time

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.config import SCHEMES, load_config
from reverb_twin.experiments.metrics import summarize
from reverb_twin.experiments.montecarlo import run_monte_carlo


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5000)
    parser.add_argument("--config", default=None, help="a TOML config (default: the paper's)")
    args = parser.parse_args()
    config = load_config(args.config)
    print(
        f"{'scheme':<12}{'steps':>8}{'power sum [W]':>15}{'SAs/QI':>8}{'RMSE x':>9}{'time [s]':>10}"
    )
    for scheme in SCHEMES:
        start = time.perf_counter()
        result = run_monte_carlo(
            scheme,
            EnergyPumpingController(scheme, config),
            config,
            args.runs,
            seed=0,
            record=(),
            progress=False,
        )
        s = summarize(result.rows)[scheme]
        print(
            f"{scheme:<12}{s['steps']['mean']:>8.1f}{s['power_sum_w']['mean']:>15.4f}"
            f"{s['sensors_per_qi']['mean']:>8.2f}{s['mrmse_position']['mean']:>9.4f}"
            f"{time.perf_counter() - start:>10.1f}"
        )


if __name__ == "__main__":
    main()
