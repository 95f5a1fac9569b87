"""An extension as a new scheme: energy-aware VoI scheduling, the paper's eq. scheduling_problema.

Algorithm 1 meets the requirement with the least-noisy SAs, whatever their distance. This
scheme minimizes the paper's weighted objective instead,

    (1 - alpha) * sum_k max(Psi_kk / xi_bar_k^2 - 1, 0)  +  alpha * sum_{m in Q} p_m / p_ref,

greedily: each step adds the available SA that lowers the objective most, and it stops when no
SA lowers it (or |Q| = C). Powers come from Lemma 1, scaled by the mean SA power p_ref so that
alpha weighs two quantities of order one. It is registered beside the paper's five schemes and
compared with REVERB on the same runs, both driven by the energy-pumping controller asking for
eta = --eta right of position -0.3:

    python examples/energy_aware_voi.py --runs 2000 --alpha 0.2 --eta 1e5
"""

from __future__ import annotations

import argparse

import numpy as np

from reverb_twin import ekf
from reverb_twin.agents import EnergyPumpingController
from reverb_twin.channel import required_power
from reverb_twin.config import load_config
from reverb_twin.experiments.evaluation import compare_schemes, comparison_table
from reverb_twin.scheduling import Schedule
from reverb_twin.schemes import register_scheme
from reverb_twin.sensors import network_from_config


def make_energy_aware_scheduler(power_w: np.ndarray, alpha: float):
    """A scheduler with the signature of voi_schedule, for SAs that transmit at ``power_w``."""
    cost = power_w / power_w.mean()

    def objective(cov: np.ndarray, xi2_bar: np.ndarray) -> np.ndarray:
        excess = np.diagonal(cov, axis1=-2, axis2=-1) / xi2_bar - 1.0
        return (1.0 - alpha) * np.clip(excess, 0.0, None).sum(axis=-1)

    def schedule(prior_cov, network, xi2_bar, max_sensors, rng=None) -> Schedule:
        b, m = len(prior_cov), network.n_sensors
        mask = np.zeros((b, m), dtype=bool)
        order = np.full((b, max_sensors), -1, dtype=np.int64)
        post = prior_cov.copy()
        for i in range(max_sensors):
            # The posterior with each candidate SA added, for every episode at once: (B, M, K, K).
            trial = np.stack(
                [
                    ekf.update_covariance(
                        post, network.H[[j]], network.noise_cov[[j]], np.ones((b, 1), bool)
                    )
                    for j in range(m)
                ],
                1,
            )
            gain = objective(post, xi2_bar)[:, None] - objective(trial, xi2_bar[:, None])
            gain = np.where(mask, -np.inf, gain - alpha * cost)
            best = np.argmax(gain, axis=1)
            go = gain[np.arange(b), best] > 0.0
            if not go.any():
                break
            rows = np.flatnonzero(go)
            mask[rows, best[rows]] = True
            order[rows, i] = best[rows]
            post[rows] = trial[rows, best[rows]]
        return Schedule(mask=mask, order=order, posterior=post)

    return schedule


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2000)
    parser.add_argument("--alpha", type=float, default=0.2)
    parser.add_argument(
        "--eta",
        type=float,
        default=1e5,
        help="the accuracy the controller requests right of position -0.3",
    )
    args = parser.parse_args()
    config = load_config()
    power = required_power(network_from_config(config).distance, config.channel)
    register_scheme(
        "energy_voi", make_energy_aware_scheduler(power, args.alpha), requests_accuracy=True
    )
    summaries = compare_schemes(
        ("reverb", "energy_voi"),
        lambda scheme: EnergyPumpingController(
            scheme, config, eta_near_goal=args.eta, near_goal=-0.3
        ),
        config,
        args.runs,
    )
    print(comparison_table(summaries))


if __name__ == "__main__":
    main()
