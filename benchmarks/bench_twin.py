"""Benchmark: one QI of DigitalTwin.step for B = 1000 episodes of the default config (its M SAs,
C and twin model, printed), against the way a user would do it without this package: a Python
loop over the episodes with one filterpy KalmanFilter each and a plain per-episode Algorithm 1.

    python benchmarks/bench_twin.py [--qis 10] [--repeats 15] [--loop-repeats 3] [--quick]

Both sides run the same workload: REVERB with eta log-uniform in [1, 1e6] per episode and QI,
true states from the twin's model plant (with process noise), the same readings, from the same
belief. Each side is warmed up, then timed over ``--qis`` QIs, ``--repeats`` times; the median
counts. ``--quick``: B = 100, 3 QIs, 3 repeats, one loop run: does it still run and agree.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy import linalg

from reverb_twin.core.config.schema import Config
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import noisy_step
from reverb_twin.core.twin import DigitalTwin
from reverb_twin.core.world import World

B = 1000  # episodes per batch; --quick makes it 100


# --------------------------------------------------------------------------------------------
# The workload
# --------------------------------------------------------------------------------------------
def qi(twin: DigitalTwin, state, force, eta, rng):
    """One QI of ``twin``, its SAs reading the true ``state`` (the world's job)."""
    return twin.step(force, eta, World(twin.plant, twin.network).observer(state, rng), rng)


def make_workload(cfg: Config, qis: int, eta: float | None, batch: int = B, seed: int = 0):
    """Run the twin's model plant and a REVERB twin for ``batch`` episodes and 50 warm-up QIs (a
    bang-bang controller pumps energy), then record ``qis`` QIs of true states, forces, eta and
    reading seeds."""
    rng = np.random.default_rng(seed)
    twin = DigitalTwin(cfg, "reverb", batch_size=batch)
    state, force = twin.plant.initial_state(batch, rng), np.zeros(batch)
    lo, hi = math.log(cfg.agent.eta_min), math.log(cfg.agent.eta_max)
    k = len(cfg.twin.dt_requirement)

    def draw_eta():
        return np.full((batch, k), eta) if eta else np.exp(rng.uniform(lo, hi, (batch, k)))

    for _ in range(50):
        state = noisy_step(twin.plant, state, force, rng)
        out = qi(twin, state, force, draw_eta(), rng)
        force = np.where(out.mean[:, 1] >= 0, 1.0, -1.0)
    belief = (twin.mean.copy(), twin.cov.copy())
    steps = []
    for t in range(qis):
        state = noisy_step(twin.plant, state, force, rng)
        steps.append((state.copy(), force.copy(), draw_eta(), 10_000 + t))
        force = np.where(state[:, 1] >= 0, 1.0, -1.0)  # fixed in advance: same for both sides
    return belief, steps


# --------------------------------------------------------------------------------------------
# Ours
# --------------------------------------------------------------------------------------------
def run_ours(cfg: Config, scheme: str, belief, steps):
    twin = DigitalTwin(cfg, scheme, batch_size=len(belief[0]))
    twin.mean, twin.cov = belief[0].copy(), belief[1].copy()
    outs = []
    for state, force, eta, seed in steps:
        outs.append(qi(twin, state, force, eta, np.random.default_rng(seed)))
    return outs


# --------------------------------------------------------------------------------------------
# The loop a user would write: plain Python per episode, filterpy for the filter
# --------------------------------------------------------------------------------------------
def car_step(plant, x: float, v: float, a: float) -> tuple[float, float, np.ndarray]:
    """MountainCarContinuous-v0 with the twin's drag c (v' = v + a p - g cos 3x - c v), in
    Python floats, with its Jacobian (clipped rows zero)."""
    power, gravity, drag = float(plant.power), float(plant.gravity), float(plant.drag)
    a = min(max(a, -1.0), 1.0)
    raw_v = v + a * power - gravity * math.cos(3 * x) - drag * v
    v2 = min(max(raw_v, -0.07), 0.07)
    raw_x = x + v2
    x2 = min(max(raw_x, -1.2), 0.6)
    wall = x2 == -1.2 and v2 < 0
    dv_dx = 3 * gravity * math.sin(3 * x) if abs(raw_v) < 0.07 else 0.0
    dv_dv = 1.0 - drag if abs(raw_v) < 0.07 else 0.0
    free = -1.2 < raw_x < 0.6
    jac = np.array(
        [
            [1.0 + dv_dx if free else 0.0, dv_dv if free else 0.0],
            [0.0 if wall else dv_dx, 0.0 if wall else dv_dv],
        ]
    )
    return x2, 0.0 if wall else v2, jac


def stacked(network, chosen):
    H = np.concatenate([network.H[m] for m in chosen])
    return H, linalg.block_diag(*[network.noise_cov[m] for m in chosen])


def algorithm_1(prior, network, xi2_bar, c, measures, variance):
    """Plain Algorithm 1 for one episode (as in tests/core/test_scheduling.py)."""
    k_dim = len(prior)
    if all(prior[k, k] <= xi2_bar[k] for k in range(k_dim)):
        return []
    chosen, post = [], prior
    while True:
        available = [m for m in range(network.n_sensors) if m not in chosen]
        features = [k for k in range(k_dim) if any(measures[m][k] for m in available)]
        if not features:
            return chosen
        k_star = max(features, key=lambda k: (post[k, k] / xi2_bar[k], -k))
        m_star = min(
            (m for m in available if measures[m][k_star]), key=lambda m: variance[m][k_star]
        )
        chosen.append(m_star)
        H, R = stacked(network, chosen)
        gain = prior @ H.T @ np.linalg.inv(H @ prior @ H.T + R)
        i_kh = np.eye(k_dim) - gain @ H
        post = i_kh @ prior @ i_kh.T + gain @ R @ gain.T
        if len(chosen) == c or all(post[k, k] <= xi2_bar[k] for k in range(k_dim)):
            return chosen


def make_loop(cfg: Config, belief):
    filters = []
    for b in range(len(belief[0])):
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.x, kf.P = belief[0][b][:, None].copy(), belief[1][b].copy()
        filters.append(kf)
    return filters


def run_loop(cfg: Config, filters, steps, readings):
    twin = DigitalTwin(cfg, "reverb", batch_size=1)  # for the network, C_u and the SA powers
    # The twin's model: its drag and its Q (C_u plus the model error's covariance).
    network, c_u, power = twin.network, twin.plant.process_noise_cov, twin.sensor_power
    measures, variance = network.measures.tolist(), network.feature_variance.tolist()
    xi2 = cfg.twin.dt_requirement
    out = []
    for t, (_, force, eta, _) in enumerate(steps):
        masks = np.zeros((len(filters), network.n_sensors), dtype=bool)
        total_power = np.zeros(len(filters))
        for b, kf in enumerate(filters):
            x2, v2, jac = car_step(twin.plant, kf.x[0, 0], kf.x[1, 0], force[b])
            kf.F, kf.Q = jac, c_u
            kf.predict()
            kf.x = np.array([[x2], [v2]])
            xi2_bar = [min(xi2[k], 1.0 / eta[b, k]) for k in range(len(xi2))]
            chosen = algorithm_1(kf.P, network, xi2_bar, cfg.twin.max_sensors, measures, variance)
            if chosen:
                H, R = stacked(network, chosen)
                kf.update(readings[t][b, chosen].reshape(-1, 1), R=R, H=H)
                masks[b, chosen] = True
                total_power[b] = sum(power[m] for m in chosen)
        out.append((np.array([kf.x[:, 0] for kf in filters]), masks, total_power))
    return out


# --------------------------------------------------------------------------------------------
def timed(fn, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--qis", type=int, default=10, help="QIs per timed run")
    parser.add_argument("--repeats", type=int, default=15, help="timed runs of ours")
    parser.add_argument("--loop-repeats", type=int, default=3, help="timed runs of the loop")
    parser.add_argument("--quick", action="store_true", help="a small run: does it still work")
    args = parser.parse_args()
    batch = B
    if args.quick:
        batch, args.qis, args.repeats, args.loop_repeats = 100, 3, 3, 1
    cfg = load_config()
    work = args.qis * batch
    m = DigitalTwin(cfg, "reverb").network.n_sensors
    print(f"B = {batch} episodes, M = {m} SAs, C = {cfg.twin.max_sensors}, {args.qis} QIs per run")

    belief, steps = make_workload(cfg, args.qis, eta=None, batch=batch)
    run_ours(cfg, "reverb", belief, steps)  # warm-up
    ours_s, ours = timed(lambda: run_ours(cfg, "reverb", belief, steps), args.repeats)

    twin = DigitalTwin(cfg, "reverb", batch_size=batch)
    readings = [
        twin.network.observe(s, np.ones((batch, m), dtype=bool), np.random.default_rng(seed))
        for s, _, _, seed in steps
    ]
    run_loop(cfg, make_loop(cfg, belief), steps[:1], readings)  # warm-up
    loop_times = []
    for _ in range(args.loop_repeats):
        filters = make_loop(cfg, belief)  # not timed: a fresh filter bank per run
        start = time.perf_counter()
        loop = run_loop(cfg, filters, steps, readings)
        loop_times.append(time.perf_counter() - start)
    loop_s = statistics.median(loop_times)

    # The two sides must agree, or the comparison means nothing.
    for o, (mean, mask, power) in zip(ours, loop, strict=True):
        assert np.array_equal(o.mask, mask), "the loop chose other SAs"
        np.testing.assert_allclose(o.mean, mean, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(o.power, power, rtol=1e-12)
    sensors = np.mean([o.mask.sum(axis=1).mean() for o in ours])

    print(f"REVERB, random eta  ({sensors:.2f} SAs/QI on average)")
    print(f"  ours (DigitalTwin.step) : {work / ours_s:12,.0f} episode-QIs/s")
    print(f"  loop (filterpy + Python): {work / loop_s:12,.0f} episode-QIs/s")
    print(f"  ratio                   : {loop_s / ours_s:12,.1f} x   (results agree)")

    belief_w, steps_w = make_workload(cfg, args.qis, eta=cfg.agent.eta_max, batch=batch)
    run_ours(cfg, "reverb", belief_w, steps_w)
    worst_s, worst = timed(lambda: run_ours(cfg, "reverb", belief_w, steps_w), args.repeats)
    sensors = np.mean([o.mask.sum(axis=1).mean() for o in worst])
    print(f"REVERB, worst case eta = 1e6 ({sensors:.2f} SAs/QI)")
    print(f"  ours                    : {work / worst_s:12,.0f} episode-QIs/s")

    run_ours(cfg, "error", belief, steps)
    error_s, _ = timed(lambda: run_ours(cfg, "error", belief, steps), args.repeats)
    print("Error-based greedy (C SAs/QI)")
    print(f"  ours                    : {work / error_s:12,.0f} episode-QIs/s")
    print("targets: ours >= 500,000 episode-QIs/s and >= 100x the loop")


if __name__ == "__main__":
    main()
