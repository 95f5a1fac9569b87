"""Energy-aware VoI scheduling: REVERB against the package's `energy` and `optimal` schemes.

Algorithm 1 (REVERB) meets the requirement with the least-noisy SAs, whatever their distance.
The `energy` scheme (reverb_twin.core.scheduling.energy) greedily minimizes the paper's weighted
objective,
eq. scheduling_problema,

    (1 - alpha) * sum_k max(Psi_kk / xi_bar_k^2 - 1, 0)  +  alpha * sum_{m in Q} p_m / p_ref,

with alpha the config's twin.energy_weight (--alpha here), and `optimal`
(reverb_twin.core.scheduling.optimal)
meets the requirement at the least total Lemma 1 power there is. All three run the same runs,
driven by the energy-pumping controller asking for eta = --eta right of position -0.3:

    python examples/energy_aware_voi.py --runs 2000 --alpha 0.2 --eta 1e5
"""

from __future__ import annotations

import argparse

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.loading import load_config
from reverb_twin.studies.evaluation import compare_schemes, comparison_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2000)
    parser.add_argument("--alpha", type=float, default=0.2, help="twin.energy_weight")
    parser.add_argument(
        "--eta",
        type=float,
        default=1e5,
        help="the accuracy the controller requests right of position -0.3",
    )
    args = parser.parse_args()
    config = load_config(overrides={"twin.energy_weight": args.alpha})
    summaries = compare_schemes(
        ("reverb", "energy", "optimal"),
        lambda scheme: EnergyPumpingController(
            scheme, config, eta_near_goal=args.eta, near_goal=-0.3
        ),
        config,
        args.runs,
    )
    print(comparison_table(summaries))


if __name__ == "__main__":
    main()
