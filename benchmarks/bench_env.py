"""Benchmark: the native batched envs against Stable-Baselines3's DummyVecEnv over single envs.

1. Environment steps per second, REVERB, 64 episodes, the same random actions on every side:
   the native Gymnasium vector env ``TwinVectorEnv(64)``, the native SB3 adapter
   ``TwinVecEnv(64)``, and the reference ``DummyVecEnv`` of 64 ``TwinEnv``
   (what SB3 users would build). Target: native >= 20x the reference.
2. PPO training throughput (timesteps per second) through ``TwinVecEnv`` against a
   ``DummyVecEnv`` of single envs, both wrapped the same way (VecNormalize) and trained with the
   same agent (``reverb_twin.agents.ppo.make_model``, the default config's ``[ppo]`` block), one
   torch thread.

Each measurement is warmed up, repeated, and the median is reported; the two sides alternate,
so a busy machine slows both alike. Before timing, the native SB3 adapter is checked against
the reference on the benchmark's own actions (the same observations), so both do the same work.

    .venv/bin/python benchmarks/bench_env.py [--envs 64] [--steps 100] [--repeats 5] [--quick]

``--quick``: 8 envs x 20 steps once, one training of the config's n_envs x n_steps per side.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np
import stable_baselines3
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from reverb_twin.agents.ppo import make_model
from reverb_twin.core.loading import load_config
from reverb_twin.envs import TwinEnv, TwinVecEnv, TwinVectorEnv

SCHEME = "reverb"


def dummy(n: int, scheme: str, config) -> DummyVecEnv:
    return DummyVecEnv([lambda: TwinEnv(scheme, config)] * n)


def time_sb3(venv, actions: np.ndarray, seed: int) -> float:
    venv.seed(seed)
    venv.reset()
    start = time.perf_counter()
    for a in actions:
        venv.step(a)
    return time.perf_counter() - start


def time_gymnasium(venv, actions: np.ndarray, seed: int) -> float:
    venv.reset(seed=seed)
    start = time.perf_counter()
    for a in actions:
        venv.step(a)
    return time.perf_counter() - start


def check_same_work(config, actions: np.ndarray, seed: int) -> float:
    """Largest observation difference between the native adapter and the reference."""
    n = actions.shape[1]
    native, ref = TwinVecEnv(n, SCHEME, config), dummy(n, SCHEME, config)
    for venv in (native, ref):
        venv.seed(seed)
    worst = float(np.abs(native.reset() - ref.reset()).max())
    for a in actions:
        obs, _, done, _ = native.step(a)
        r_obs, _, r_done, _ = ref.step(a)
        if not np.array_equal(done, r_done):
            raise AssertionError("the native env and the reference ended different episodes")
        worst = max(worst, float(np.abs(obs - r_obs).max()))
    if worst > 1e-5:
        raise AssertionError(f"the native env and the reference disagree by {worst}")
    return worst


def bench_steps(config, n_envs: int, steps: int, repeats: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    action_dim = TwinEnv(SCHEME, config).action_space.shape[0]
    actions = rng.uniform(-1, 1, (steps, n_envs, action_dim)).astype(np.float32)
    worst = check_same_work(config, actions[: min(steps, 60)], seed)
    sides = {
        "native VectorEnv (Gymnasium)": (TwinVectorEnv(n_envs, SCHEME, config), False),
        "native VecEnv (SB3 adapter)": (TwinVecEnv(n_envs, SCHEME, config), True),
        "DummyVecEnv of single envs": (dummy(n_envs, SCHEME, config), True),
    }
    warm = actions[:10]
    for venv, sb3 in sides.values():
        (time_sb3 if sb3 else time_gymnasium)(venv, warm, seed)
    times: dict[str, list[float]] = {name: [] for name in sides}
    for r in range(repeats):
        for name, (venv, sb3) in sides.items():
            times[name].append((time_sb3 if sb3 else time_gymnasium)(venv, actions, seed + r))
    print(
        f"\n1. env steps/s: scheme {SCHEME}, {n_envs} envs x {steps} steps, median of {repeats}"
        f" (native vs reference observations agree to {worst:.1e})"
    )
    rate = {name: n_envs * steps / statistics.median(t) for name, t in times.items()}
    ref = rate["DummyVecEnv of single envs"]
    for name, value in rate.items():
        spread = f"{min(times[name]):.3f}-{max(times[name]):.3f} s"
        print(f"   {name:<30} {value:>10,.0f} steps/s  ({spread})  {value / ref:6.1f}x")
    ratio = rate["native VectorEnv (Gymnasium)"] / ref
    verdict = "meets" if ratio >= 20 else "misses"
    print(f"   ratio native VectorEnv / DummyVecEnv = {ratio:.1f}x ({verdict} the 20x target)")


def train_seconds(base, config, timesteps: int, seed: int) -> float:
    base.seed(seed)
    _, model = make_model(base, config, seed)
    start = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    return time.perf_counter() - start


def bench_training(config, timesteps: int, repeats: int, seed: int) -> None:
    hp = config.ppo
    sides = {
        "native TwinVecEnv": lambda: TwinVecEnv(hp.n_envs, SCHEME, config),
        "DummyVecEnv of single envs": lambda: dummy(hp.n_envs, SCHEME, config),
    }
    for make in sides.values():  # warm-up: torch kernels, imports
        train_seconds(make(), config, hp.n_envs * hp.n_steps, seed)
    times: dict[str, list[float]] = {name: [] for name in sides}
    for r in range(repeats):
        for name, make in sides.items():
            times[name].append(train_seconds(make(), config, timesteps, seed + r))
    print(
        f"\n2. PPO training: scheme {SCHEME}, {timesteps} timesteps, {hp.n_envs} envs, n_steps "
        f"{hp.n_steps}, batch {hp.batch_size}, {hp.n_epochs} epochs, gSDE {hp.use_sde}, "
        f"VecNormalize, 1 torch thread, median of {repeats}"
    )
    fps = {name: timesteps / statistics.median(t) for name, t in times.items()}
    ref = fps["DummyVecEnv of single envs"]
    for name, value in fps.items():
        spread = f"{min(times[name]):.2f}-{max(times[name]):.2f} s"
        print(f"   {name:<30} {value:>10,.0f} timesteps/s  ({spread})  {value / ref:6.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=100, help="vector steps per repetition")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--train-timesteps", type=int, default=8192)
    parser.add_argument("--train-repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="a small run: does it still work")
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = load_config()
    if args.quick:
        args.envs, args.steps, args.repeats, args.train_repeats = 8, 20, 1, 1
        args.train_timesteps = config.ppo.n_envs * config.ppo.n_steps
    print(
        f"reverb-twin env benchmark: Python {platform.python_version()}, NumPy {np.__version__}, "
        f"torch {torch.__version__}, SB3 {stable_baselines3.__version__}, "
        f"{platform.machine()} ({platform.processor() or 'unknown CPU'})"
    )
    started = time.perf_counter()
    bench_steps(config, args.envs, args.steps, args.repeats, args.seed)
    bench_training(config, args.train_timesteps, args.train_repeats, args.seed)
    print(f"\ntotal {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
