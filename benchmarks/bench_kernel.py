"""Benchmark: the physical limit of one QI. The default scenario's QI as one numba-compiled
kernel against our numpy code, on the same B = 1000 episodes, side by side.

One QI, closed loop, per episode: the agent's observation of the belief, the policy's forward
pass (an MLP of the shipped REVERB policy's shape, its weights read from the policy file as numpy
arrays, no torch), eta -> xi_bar^2 (eq. glob_qos), the EKF prediction with the twin's model
(eq. prior_error, mu_prior), Algorithm 1 (its posterior in Joseph form, eq. pos_variance) and the
mean's update (eq. pos_update). Ours: ``TwinEngine.observation``, the MLP in numpy and
``DigitalTwin.step`` (input checks included, as a user runs it). The kernel: compiled loops over
the episodes (the actor's layers one BLAS call each), one thread, for the default plant
(Mountain Car) and a network of D = 1 readings per SA. The sizes (M, K, C, the network, the
model, the requirement) come from the config. Both sides start from the same belief, read the
same readings and must agree (masks equal, means and covariances to 1e-9), or the ratio means
nothing.

    python benchmarks/bench_kernel.py [--qis 10] [--repeats 7] [--quick]

``--quick``: B = 100, 3 QIs, 2 repeats: that it compiles, agrees and prints its ratio.
"""

# ruff: noqa: E402 (BLAS's threads are set before numpy is imported)
from __future__ import annotations

import os

# One thread on both sides: the kernel is one loop, and BLAS's threads spin on a busy machine.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse
import io
import json
import statistics
import time
import zipfile

import numba
import numpy as np

from reverb_twin.agents import shipped_policy_path
from reverb_twin.core.engine import _LOG_STD_FLOOR, OBSERVATION_BOUND, TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.world import Readings
from reverb_twin.simulation.montecarlo import run_generator

B = 1000
SCHEME = "reverb"


# --------------------------------------------------------------------------------------------
# The policy's actor from the policy file, as numpy arrays
# --------------------------------------------------------------------------------------------
def actor_weights(path) -> dict[str, np.ndarray]:
    """The actor's layers and the observation normalization of a policy file (float64)."""
    with zipfile.ZipFile(path) as archive:
        meta = json.loads(archive.read("meta.json"))
        weights = np.load(io.BytesIO(archive.read("weights.npz")), allow_pickle=False)
        norm = np.load(io.BytesIO(archive.read("normalization.npz")), allow_pickle=False)
        layers = sorted(
            {k.rsplit(".", 1)[0] for k in weights if k.startswith("mlp_extractor.policy_net.")}
        )
        if len(layers) != 2:
            raise SystemExit(f"{path}: the kernel is written for 2 hidden layers, not {layers}")
        w = {
            "w0": weights[f"{layers[0]}.weight"],
            "b0": weights[f"{layers[0]}.bias"],
            "w1": weights[f"{layers[1]}.weight"],
            "b1": weights[f"{layers[1]}.bias"],
            "wa": weights["action_net.weight"],
            "ba": weights["action_net.bias"],
        }
        w = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in w.items()}
        w["obs_mean"], w["obs_scale"] = norm["mean"], np.sqrt(norm["var"] + meta["epsilon"])
        w["clip_obs"] = float(meta["clip_obs"])
    return w


def mlp(w: dict[str, np.ndarray], observation: np.ndarray) -> np.ndarray:
    """The deterministic action (B, A): VecNormalize, two tanh layers, the action head, clipped
    to [-1, 1] (SB3's MlpPolicy; gSDE's mean action)."""
    x = np.clip((observation - w["obs_mean"]) / w["obs_scale"], -w["clip_obs"], w["clip_obs"])
    h = np.tanh(x @ w["w0"].T + w["b0"])
    h = np.tanh(h @ w["w1"].T + w["b1"])
    return np.clip(h @ w["wa"].T + w["ba"], -1.0, 1.0)


# --------------------------------------------------------------------------------------------
# Ours: the library's numpy code
# --------------------------------------------------------------------------------------------
def qi_numpy(engine: TwinEngine, w, readings: np.ndarray) -> np.ndarray:
    """One QI of every episode; the readings (B, M, D) are what all SAs would report. Returns
    the mask (B, M) of the SAs scheduled."""
    action = mlp(w, engine.observation().astype(np.float64))
    force, eta = engine.plant_action(action), engine.eta_from_action(action)
    return engine.twin.step(force, eta, lambda mask, exact: Readings(readings), rng=None).mask


# --------------------------------------------------------------------------------------------
# The kernel
# --------------------------------------------------------------------------------------------
@numba.njit
def qi_kernel(mean, cov, z, mask, w0t, b0, w1t, b1, wat, ba, obs_mean, obs_scale, clip_obs, c):
    """One QI of every episode in place: mean (B, 2), cov (B, 2, 2), z (B, M), mask (B, M);
    the layers' weights transposed (in, out). ``c`` packs the constants (:func:`constants`)."""
    n, m = z.shape
    low, high, xi2, q = c[0:2], c[2:4], c[4:6], c[6:10]
    power, gravity, drag, max_speed = c[10], c[11], c[12], c[13]
    log_eta_lo, log_eta_hi, max_sensors = c[14], c[15], int(c[16])
    floor, bound = c[17], c[18]
    h_row, r_var, fvar = c[19 : 19 + 2 * m], c[19 + 2 * m : 19 + 3 * m], c[19 + 3 * m :]
    x = np.empty((n, 4))
    p = np.empty((2, 2))
    for b in range(n):  # the observation (TwinEngine.observation, float32), normalized
        for k in range(2):
            s = 2.0 * (mean[b, k] - low[k]) / (high[k] - low[k]) - 1.0
            std = max(np.sqrt(max(cov[b, k, k], 0.0)), floor) / np.sqrt(xi2[k])
            u = (np.log10(std) + 1.5) / 1.5
            x[b, k] = np.float64(np.float32(min(max(s, -bound), bound)))
            x[b, 2 + k] = np.float64(np.float32(min(max(u, -bound), bound)))
        for i in range(4):
            v = (x[b, i] - obs_mean[i]) / obs_scale[i]
            x[b, i] = min(max(v, -clip_obs), clip_obs)
    # The actor for the whole batch at once: BLAS beats a per-episode loop (no SIMD there).
    actions = np.minimum(np.maximum(np.tanh(np.tanh(x @ w0t + b0) @ w1t + b1) @ wat + ba, -1), 1)
    for b in range(n):
        act = actions[b]
        # eta -> xi_bar^2
        span = log_eta_hi - log_eta_lo
        xb0 = min(xi2[0], 1.0 / np.exp(log_eta_lo + (act[1] + 1.0) / 2.0 * span))
        xb1 = min(xi2[1], 1.0 / np.exp(log_eta_lo + (act[2] + 1.0) / 2.0 * span))
        # EKF prediction with the twin's Mountain Car (its drag) and Q
        pos, vel = mean[b, 0], mean[b, 1]
        force = min(max(act[0], -1.0), 1.0)
        raw_v = (vel + force * power - gravity * np.cos(3 * pos)) - drag * vel
        v2 = min(max(raw_v, -max_speed), max_speed)
        raw_x = pos + v2
        x2 = min(max(raw_x, low[0]), high[0])
        wall = x2 == low[0] and v2 < 0
        v_free, x_free = abs(raw_v) < max_speed, low[0] < raw_x < high[0]
        j10 = 3 * gravity * np.sin(3 * pos) if v_free else 0.0
        j11 = 1.0 - drag if v_free else 0.0
        j00, j01 = (1.0 + j10, j11) if x_free else (0.0, 0.0)
        if wall:
            j10, j11 = 0.0, 0.0
        mean[b, 0], mean[b, 1] = x2, 0.0 if wall else v2
        a00, a01, a10, a11 = cov[b, 0, 0], cov[b, 0, 1], cov[b, 1, 0], cov[b, 1, 1]
        t00, t01 = j00 * a00 + j01 * a10, j00 * a01 + j01 * a11
        t10, t11 = j10 * a00 + j11 * a10, j10 * a01 + j11 * a11
        p[0, 0] = t00 * j00 + t01 * j01 + q[0]
        p[0, 1] = t00 * j10 + t01 * j11 + q[1]
        p[1, 0] = t10 * j00 + t11 * j01 + q[2]
        p[1, 1] = t10 * j10 + t11 * j11 + q[3]
        off = 0.5 * (p[0, 1] + p[1, 0])
        p[0, 1], p[1, 0] = off, off
        prior0, prior1 = mean[b, 0], mean[b, 1]
        # Algorithm 1: k* by the posterior's ratio, the least-variance free SA for it
        post00, post01, post11 = p[0, 0], p[0, 1], p[1, 1]
        chosen = 0
        mask[b, :] = False
        if post00 > xb0 or post11 > xb1:
            while chosen < max_sensors:
                r0, r1 = post00 / xb0, post11 / xb1
                best, m_star = np.inf, -1
                k_star = -1
                for kk in range(2):  # features some free SA measures, largest ratio first
                    for mm in range(m):
                        if not mask[b, mm] and fvar[mm * 2 + kk] < np.inf:
                            ratio = r0 if kk == 0 else r1
                            if k_star < 0 or ratio > (r0 if k_star == 0 else r1):
                                k_star = kk
                            break
                if k_star < 0:
                    break
                for mm in range(m):
                    if not mask[b, mm] and fvar[mm * 2 + k_star] < best:
                        best, m_star = fvar[mm * 2 + k_star], mm
                mask[b, m_star] = True
                chosen += 1
                # Joseph step with H = h (1, 2), R = r
                g0, g1 = h_row[2 * m_star], h_row[2 * m_star + 1]
                hp0, hp1 = g0 * post00 + g1 * post01, g0 * post01 + g1 * post11
                s_inv = 1.0 / (hp0 * g0 + hp1 * g1 + r_var[m_star])
                k0, k1 = hp0 * s_inv, hp1 * s_inv
                i00, i01, i10, i11 = 1.0 - k0 * g0, -k0 * g1, -k1 * g0, 1.0 - k1 * g1
                u00, u01 = i00 * post00 + i01 * post01, i00 * post01 + i01 * post11
                u10, u11 = i10 * post00 + i11 * post01, i10 * post01 + i11 * post11
                rr = r_var[m_star]
                n00 = u00 * i00 + u01 * i01 + k0 * rr * k0
                n01 = u00 * i10 + u01 * i11 + k0 * rr * k1
                n10 = u10 * i00 + u11 * i01 + k1 * rr * k0
                n11 = u10 * i10 + u11 * i11 + k1 * rr * k1
                post00, post01, post11 = n00, 0.5 * (n01 + n10), n11
                if post00 <= xb0 and post11 <= xb1:
                    break
        # the mean: s_pos = s_pr + Psi_pos sum_Q H^T R^-1 (z - H s_pr)
        info0, info1 = 0.0, 0.0
        for mm in range(m):
            if mask[b, mm]:
                g0, g1 = h_row[2 * mm], h_row[2 * mm + 1]
                e = (z[b, mm] - (g0 * prior0 + g1 * prior1)) / r_var[mm]
                info0 += g0 * e
                info1 += g1 * e
        mean[b, 0] = prior0 + post00 * info0 + post01 * info1
        mean[b, 1] = prior1 + post01 * info0 + post11 * info1
        cov[b, 0, 0], cov[b, 0, 1], cov[b, 1, 0], cov[b, 1, 1] = post00, post01, post01, post11


def constants(engine: TwinEngine) -> np.ndarray:
    """The kernel's constants, packed: bounds, xi^2, Q, the model, eta's range, C, the network."""
    twin, plant, net = engine.twin, engine.twin.plant, engine.twin.network
    _, d, k = net.H.shape
    if (d, k) != (1, 2) or plant.low.size != 2:
        raise SystemExit(f"the kernel is written for Mountain Car and D = 1, not D, K = {d, k}")
    return np.concatenate(
        [
            plant.low,
            plant.high,
            twin.xi2,
            plant.process_noise_cov.ravel(),
            [float(plant.power), float(plant.gravity), float(plant.drag), plant.max_speed],
            [engine.log_eta_min, engine.log_eta_max, twin.max_sensors],
            [_LOG_STD_FLOOR, OBSERVATION_BOUND],
            net.H[:, 0, :].ravel(),
            net.noise_cov[:, 0, 0],
            net.feature_variance.ravel(),
        ]
    )


# --------------------------------------------------------------------------------------------
def record(engine: TwinEngine, w, qis: int, warm_up: int = 90):
    """The policy's closed loop for ``warm_up`` QIs (the real world: drag, process noise; by
    QI 90 the policy asks for accuracy, 5-10 SAs per QI, above the episode's mean of about 3);
    the twin's belief then, and every SA's readings of the true states of the ``qis`` QIs after."""
    n, net = engine.n, engine.twin.network
    everyone = np.arange(n)
    streams = EpisodeStreams([run_generator(0, r) for r in range(n)])
    obs = engine.reset(everyone, streams)
    belief, readings = None, []
    for t in range(warm_up + qis):
        if t == warm_up:
            belief = (engine.twin.mean.copy(), engine.twin.cov.copy())
        out = engine.step(mlp(w, obs.astype(np.float64)), streams, everyone)
        obs = out.observation
        if t >= warm_up:
            all_sas = np.ones((n, net.n_sensors), dtype=bool)
            readings.append(net.observe(out.info["true_state"], all_sas, streams))
    return belief, readings


def run_numpy(engine, w, belief, readings):
    engine.twin.mean, engine.twin.cov = belief[0].copy(), belief[1].copy()
    states = []
    for z in readings:
        mask = qi_numpy(engine, w, z)
        states.append((engine.twin.mean.copy(), engine.twin.cov.copy(), mask))
    return states


def run_kernel(c, w, belief, readings):
    mean, cov = belief[0].copy(), belief[1].copy()
    mask = np.zeros(readings[0].shape[:2], dtype=np.bool_)
    args = [
        np.ascontiguousarray(w[k].T) if k.startswith("w") else w[k]
        for k in ("w0", "b0", "w1", "b1", "wa", "ba", "obs_mean", "obs_scale")
    ]
    states = []
    for z in readings:
        qi_kernel(mean, cov, z[..., 0], mask, *args, w["clip_obs"], c)
        states.append((mean.copy(), cov.copy(), mask.copy()))
    return states


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--qis", type=int, default=10, help="QIs per timed run")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--quick", action="store_true", help="a small run: does it still work")
    args = parser.parse_args()
    batch = B
    if args.quick:
        batch, args.qis, args.repeats = 100, 3, 2
    config = load_config()
    engine = TwinEngine(config, SCHEME, n_episodes=batch)
    w = actor_weights(shipped_policy_path(SCHEME, config.plant.name))
    c = constants(engine)
    net = engine.twin.network
    belief, readings = record(engine, w, args.qis)

    started = time.perf_counter()
    kernel = run_kernel(c, w, belief, readings)  # compiles
    compile_s = time.perf_counter() - started
    ours = run_numpy(engine, w, belief, readings)
    masks = []
    for t, ((mean, cov, mask), (o_mean, o_cov, o_mask)) in enumerate(
        zip(kernel, ours, strict=True)
    ):
        assert np.array_equal(mask, o_mask), f"QI {t}: the kernel chose other SAs"
        np.testing.assert_allclose(mean, o_mean, rtol=1e-9, atol=1e-12, err_msg=f"QI {t}")
        np.testing.assert_allclose(cov, o_cov, rtol=1e-9, atol=1e-15, err_msg=f"QI {t}")
        masks.append(mask.sum(axis=1).mean())

    times: dict[str, list[float]] = {"numpy (ours)": [], "numba kernel": []}
    for _ in range(args.repeats):  # alternate, so a busy machine slows both alike
        for name, run in (
            ("numpy (ours)", lambda: run_numpy(engine, w, belief, readings)),
            ("numba kernel", lambda: run_kernel(c, w, belief, readings)),
        ):
            start = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - start)
    work = batch * args.qis
    rate = {name: work / statistics.median(t) for name, t in times.items()}
    print(
        f"one QI of {SCHEME} (observation, policy MLP {w['w0'].shape[0]}x{w['w1'].shape[0]}, "
        f"predict, Algorithm 1, update): B = {batch}, M = {net.n_sensors}, "
        f"C = {engine.twin.max_sensors}, {args.qis} QIs per run, median of {args.repeats}; "
        f"{np.mean(masks):.2f} SAs per QI; kernel compiled in {compile_s:.1f} s"
    )
    for name, value in rate.items():
        spread = f"{min(times[name]) * 1e3:.1f}-{max(times[name]) * 1e3:.1f} ms"
        print(f"  {name:<14} {value:>12,.0f} episode-QIs/s  ({spread})")
    ratio = rate["numba kernel"] / rate["numpy (ours)"]
    print(f"  ratio kernel / ours: {ratio:.1f}x   (results agree to 1e-9)")


if __name__ == "__main__":
    main()
