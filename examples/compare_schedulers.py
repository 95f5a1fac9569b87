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
from reverb_twin.core.loading import load_config
from reverb_twin.core.schemes import PAPER_SCHEMES as SCHEMES
from reverb_twin.studies.evaluation import compare_schemes, comparison_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5000)
    parser.add_argument("--config", default=None, help="a TOML config (default: the paper's)")
    args = parser.parse_args()
    config = load_config(args.config)
    start = time.perf_counter()
    summaries = compare_schemes(
        SCHEMES, lambda scheme: EnergyPumpingController(scheme, config), config, args.runs
    )
    print(comparison_table(summaries))
    print(f"{len(SCHEMES)} schemes x {args.runs} runs in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
