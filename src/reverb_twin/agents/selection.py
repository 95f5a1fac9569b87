"""Training that evaluates itself: issue 10's fallback for schemes whose PPO training is not
monotone.

Traditional acts on raw, noisy readings. Under the calibrated scenario its deterministic policy
can reach the goal in 100% of episodes after 20k timesteps and in 0% after 120k (measured, seed
7): PPO optimizes the exploring policy, and on noisy observations its mean drifts to a saturated
bang-bang that dithers when the reading's sign is wrong. So for the schemes listed in
``ppo.select_schemes``, training scores its deterministic policy every ``ppo.select_every``
timesteps on ``ppo.select_episodes`` episodes of its own (seed ``ppo.select_seed``, never an
evaluation seed of the benchmarks or of ``reproduce``) and keeps the best: among the scores that
reach ``ppo.select_min_success`` the one of fewest steps, else the one of fewest steps (a failed
episode counts the step limit). A training none of whose scores reaches it restarts under a
derived seed (:func:`attempt_seed`), up to ``ppo.max_attempts`` attempts. Every score of every
attempt is recorded in the policy's meta (``selection``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from reverb_twin.agents.policy_file import TrainedPolicy, policy_from_bytes
from reverb_twin.core.engine import TwinEngine
from reverb_twin.envs.vector import episode_streams


def attempt_seed(seed: int, attempt: int) -> int:
    """The training seed of attempt ``attempt`` (0 is ``seed`` itself): a SeedSequence draw, so
    that no attempt reuses another training seed by accident."""
    if attempt == 0:
        return seed
    state = np.random.SeedSequence((seed, attempt)).generate_state(1, dtype=np.uint32)
    return int(state[0] >> 1)  # SB3 and torch take seeds below 2^31


def score(policy: TrainedPolicy, episodes: int, seed: int) -> tuple[float, float]:
    """Success rate and mean steps of ``policy`` (deterministic) over ``episodes`` episodes of
    its scheme under its config, episode i seeded seed + i; a failure counts the step limit."""
    engine = TwinEngine(policy.config, policy.scheme, episodes)
    streams = episode_streams(seed, episodes)
    obs = engine.reset(np.arange(episodes), streams)
    success = np.zeros(episodes, dtype=bool)
    steps = np.zeros(episodes, dtype=np.int64)
    active = np.arange(episodes)
    while active.size:
        out = engine.step(policy.act(obs[active]), streams[active], active)
        obs[active] = out.observation
        steps[active] += 1
        success[active] |= out.terminated
        active = active[~(out.terminated | out.truncated)]
    return float(success.mean()), float(steps.mean())


@dataclass
class Attempt:
    """One training run of a selected scheme: its seed and every score on its way."""

    seed: int
    scores: list[dict[str, float]] = field(default_factory=list)
    min_success: float = 0.95
    best: TrainedPolicy | None = None
    best_score: tuple[float, float] = (-1.0, np.inf)

    def better(self, success: float, steps: float) -> bool:
        """Whether a score beats the best so far: passing first, then fewer steps."""
        old_success, old_steps = self.best_score
        return (success >= self.min_success, -steps) > (
            old_success >= self.min_success,
            -old_steps,
        )

    @property
    def passed(self) -> bool:
        """Whether the attempt's best score reaches the success share asked for."""
        return self.best_score[0] >= self.min_success

    def record(self) -> dict[str, object]:
        """The attempt as JSON-ready data (seed, scores, best success, steps) for the meta."""
        success, steps = self.best_score
        return {
            "seed": self.seed,
            "scores": self.scores,
            "best_success": success,
            "best_steps": steps,
            "best_timesteps": None if self.best is None else self.best.meta["total_timesteps"],
        }


class SelectBest(BaseCallback):
    """Score the policy every ``every`` timesteps (``snapshot(timesteps)`` builds it) and keep
    the best in ``attempt``."""

    def __init__(self, attempt: Attempt, snapshot, every: int, episodes: int, seed: int) -> None:
        super().__init__()
        self.attempt, self.snapshot = attempt, snapshot
        self.every, self.episodes, self.seed = every, episodes, seed
        self._next = every

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next:
            return True
        self._next += self.every
        policy = self.snapshot(self.num_timesteps)
        success, steps = score(policy, self.episodes, self.seed)
        self.attempt.scores.append(
            {"timesteps": self.num_timesteps, "success": success, "steps": steps}
        )
        if self.attempt.better(success, steps):
            # The live network keeps training: keep the scored weights, as a policy file holds them.
            kept = policy_from_bytes(policy.to_bytes())
            self.attempt.best, self.attempt.best_score = kept, (success, steps)
        return True


def selection_lines(selection: dict | None) -> list[str]:
    """What ``reverb-twin train`` prints about a self-evaluated training: one line per attempt
    (its seed, its best score and where), and which attempt was kept."""
    if not selection:
        return []
    lines = [
        f"self-evaluation: {selection['episodes']} episodes (seed {selection['seed']}) every "
        f"{selection['every']} timesteps, pass at >= {selection['min_success']:.0%} success"
    ]
    for i, attempt in enumerate(selection["attempts"]):
        kept = " (kept)" if i == selection["chosen_attempt"] else ""
        lines.append(
            f"  attempt {i + 1}, seed {attempt['seed']}: best {attempt['best_success']:.0%} "
            f"success, {attempt['best_steps']:.1f} steps at {attempt['best_timesteps']} "
            f"timesteps, of {len(attempt['scores'])} scores{kept}"
        )
    if not selection["passed"]:
        lines.append("  no attempt passed: the kept policy is the one of fewest steps")
    return lines
