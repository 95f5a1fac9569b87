"""The rules that choose the default model mismatch (issue 17), and their table.

    .venv/bin/python docs/calibration/mismatch_rule.py

Under 0.2's default the twin knew the car's exact model, so its own prediction controlled the
car and REVERB's accuracy request did nothing. The default now gives the true car a
velocity-proportional drag c (v <- v - c v each QI), drawn per episode, c ~ U[0, c_max], which
the twin never sees. Every number is chosen by a rule on the plant and on a baseline controller
(the energy-pumping heuristic on the true state), never on REVERB's figures:

1. c_max: half the drag at which the heuristic stops reaching the goal in >= 99% of episodes
   (bisection to 0.0005 on 200 episodes per point), to one significant figure, so that every
   drawn car can be driven to the goal with a margin;
2. the twin's drag: the range's mean, c_max / 2;
3. the twin's model error: (c_model - c) v enters v and, through x' = x + v', x alike; its
   moment-matched covariance is Var(c) E[v^2] [[1, 1], [1, 1]], Var(c) = c_max^2 / 12 and
   E[v^2] over the heuristic's episodes under the chosen range;
4. a constant full push (a = +1 every QI) must reach the goal in <= 1% of 2000 episodes, as the
   rule for C_u asks (process_noise_rule.py): drag only takes energy away, so it holds a fortiori.

Writes docs/calibration/mismatch_rule.md.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from reverb_twin.agents.heuristic import EnergyPumpingController
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.envs.vector import episode_streams

HERE = Path(__file__).parent
EXACT_MODEL = HERE.parent.parent / "configs" / "exact-model.toml"
MIN_SUCCESS = 0.99
BISECTION_EPISODES = 200
EPISODES = 2000
MAX_PUSH_SUCCESS = 0.01
SEED = 1000


def run(config: Config, act, episodes: int) -> tuple[float, float, float]:
    """Success rate, mean steps and E[v^2] of ``act`` (observation -> action) driving Perfect's
    twin (the true state) over ``episodes`` episodes, episode i seeded SEED + i."""
    engine = TwinEngine(config, "perfect", episodes)
    streams = episode_streams(SEED, episodes)
    obs = engine.reset(np.arange(episodes), streams)
    success = np.zeros(episodes, dtype=bool)
    steps = np.zeros(episodes, dtype=np.int64)
    speed2: list[np.ndarray] = []
    active = np.arange(episodes)
    while active.size:
        out = engine.step(act(obs[active]), streams[active], active)
        obs[active] = out.observation
        speed2.append(out.info["true_state"][:, 1] ** 2)
        steps[active] += 1
        success[active] |= out.terminated
        active = active[~(out.terminated | out.truncated)]
    return float(success.mean()), float(steps.mean()), float(np.concatenate(speed2).mean())


def push(observation: np.ndarray) -> np.ndarray:
    return np.ones((len(observation), 1), dtype=np.float32)


def with_drag(low: float, high: float) -> Config:
    return load_config(EXACT_MODEL, {"plant.parameter_ranges": {"drag": [low, high]}})


def main() -> None:
    heuristic = EnergyPumpingController("perfect", load_config(EXACT_MODEL)).act
    rows = []
    low, high = 0.0, 0.08
    while high - low > 0.0005:
        drag = (low + high) / 2
        success, steps, _ = run(with_drag(drag, drag), heuristic, BISECTION_EPISODES)
        rows.append(f"| {drag:.5f} | {success:.1%} | {steps:.1f} |")
        print(rows[-1], flush=True)
        low, high = (drag, high) if success >= MIN_SUCCESS else (low, drag)
    critical = low
    c_max = float(f"{critical / 2:.1g}")
    chosen = with_drag(0.0, c_max)
    success, steps, speed2 = run(chosen, heuristic, EPISODES)
    push_success, _, _ = run(chosen, push, EPISODES)
    error = c_max**2 / 12 * speed2
    verdict = "holds" if push_success <= MAX_PUSH_SUCCESS else "FAILS"
    lines = [
        "# The default model mismatch (drag)",
        "",
        "Written by `docs/calibration/mismatch_rule.py` (its docstring states the rules).",
        f"Heuristic on the true state, drag fixed, {BISECTION_EPISODES} episodes per point:",
        "",
        "| drag c | success | mean steps |",
        "|---:|---:|---:|",
        *rows,
        "",
        f"- The heuristic holds >= {MIN_SUCCESS:.0%} up to c = {critical:.4f}; c_max = half of",
        f"  it to one significant figure: **{c_max:g}**; the twin assumes c = {c_max / 2:g}.",
        f"- Under c ~ U[0, {c_max:g}] ({EPISODES} episodes, seed {SEED}): the heuristic reaches",
        f"  the goal in {success:.1%} of episodes in {steps:.1f} QIs; E[v^2] = {speed2:.4g}.",
        f"- Model error covariance Var(c) E[v^2] = {c_max:g}^2 / 12 x {speed2:.4g} =",
        f"  **{error:.3g}** in every entry of [[1, 1], [1, 1]] (twin.model_error_cov).",
        f"- A constant full push reaches the goal in {push_success:.2%} of {EPISODES} episodes",
        f"  (rule: <= {MAX_PUSH_SUCCESS:.0%}): {verdict}.",
        "",
    ]
    assert math.isfinite(error)
    (HERE / "mismatch_rule.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
