"""Train the paper's actor-critic agent (PPO, Sec. III) with Stable-Baselines3.

PPO collects straight from the native batched env (``TwinVecEnv``) through
VecNormalize, with generalized state-dependent exploration (gSDE). The hyperparameters live in
the config's ``[ppo]`` section. Same scheme, config and seed give the same policy.

This module and the training callbacks (:mod:`~reverb_twin.agents.curriculum`,
:mod:`~reverb_twin.agents.selection`, :mod:`reverb_twin.envs.sb3`) are the only ones that import
torch and SB3 (the ``train`` extra): a trained policy leaves here as plain arrays
(:func:`policy_from_model`) and acts in numpy.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from tqdm.auto import tqdm

from reverb_twin.agents.curriculum import MismatchCurriculum
from reverb_twin.agents.policy_file import TrainedPolicy
from reverb_twin.agents.selection import Attempt, SelectBest, attempt_seed, score
from reverb_twin.core.config.checks import COUNT, LEGACY_SEED, check_integer
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import TwinEngine, check_scheme
from reverb_twin.envs import TwinVecEnv
from reverb_twin.envs.spaces import action_space, observation_space


def build_actor_critic(
    scheme: str, config: Config, architecture: dict[str, Any]
) -> ActorCriticPolicy:
    """A fresh ``ActorCriticPolicy``, as ``PPO("MlpPolicy")`` builds it, for ``scheme``'s env
    under ``config`` (its observation and action spaces come from the env's engine).

    Its random initial weights come from a forked torch generator, so that building one leaves
    the caller's random stream alone.
    """
    engine = TwinEngine(config, scheme, 1)
    with torch.random.fork_rng(devices=[]):
        policy = ActorCriticPolicy(
            observation_space(engine),
            action_space(engine),
            lambda _: 0.0,  # the optimizer's learning rate: a rebuilt policy is not trained here
            net_arch=architecture["net_arch"],
            use_sde=architecture["use_sde"],
            log_std_init=architecture["log_std_init"],
        )
    return policy.to("cpu")


def policy_from_model(
    actor_critic: ActorCriticPolicy,
    scheme: str,
    config: Config,
    obs_mean: np.ndarray,
    obs_var: np.ndarray,
    meta: dict[str, Any],
    clip_obs: float,
    epsilon: float,
) -> TrainedPolicy:
    """A :class:`TrainedPolicy` holding a copy of ``actor_critic``'s weights (it may train on).

    Refuses a network a policy file cannot describe, since the numpy actor would act otherwise
    than it: another class, other spaces than the env's for this scheme and config, or other
    constructor settings than net_arch, use_sde and log_std_init (another activation, say).
    """
    architecture = {
        "net_arch": actor_critic.net_arch,
        "use_sde": actor_critic.use_sde,
        "log_std_init": actor_critic.log_std_init,
    }
    rebuilt = build_actor_critic(scheme, config, architecture)
    ours, theirs = (
        {k: v for k, v in p._get_constructor_parameters().items() if k != "lr_schedule"}
        for p in (actor_critic, rebuilt)
    )
    if type(actor_critic) is not type(rebuilt) or ours != theirs:
        raise ValueError(
            "only Stable-Baselines3's MlpPolicy for this scheme's env, with net_arch, use_sde "
            "and log_std_init as its only settings, can be saved as a policy file"
        )
    weights = {k: v.detach().cpu().numpy().copy() for k, v in actor_critic.state_dict().items()}
    return TrainedPolicy(
        scheme=scheme,
        weights=weights,
        architecture=architecture,
        obs_mean=obs_mean,
        obs_var=obs_var,
        config=config,
        meta=meta,
        clip_obs=clip_obs,
        epsilon=epsilon,
    )


def actor_critic_of(policy: TrainedPolicy) -> ActorCriticPolicy:
    """SB3's ``ActorCriticPolicy`` with ``policy``'s weights (to train it on, or to check the
    numpy actor against SB3's own ``predict``)."""
    actor_critic = build_actor_critic(policy.scheme, policy.config, policy.architecture)
    state = {k: torch.from_numpy(np.array(v)) for k, v in policy.weights.items()}
    actor_critic.load_state_dict(state, strict=True)
    return actor_critic


class _ProgressBar(BaseCallback):
    """A tqdm bar over timesteps, showing the recent mean episode length."""

    def __init__(self, total: int, label: str) -> None:
        super().__init__()
        self.bar = tqdm(total=total, desc=label, unit="step", dynamic_ncols=True, mininterval=1.0)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        episodes = self.model.ep_info_buffer
        if episodes and self.n_calls % 50 == 0:
            self.bar.set_postfix(ep_len=f"{np.mean([e['l'] for e in episodes]):.0f}")
        return True

    def _on_training_end(self) -> None:
        self.bar.close()

    def abandon(self) -> None:
        """Clear the bar after a failed training, so that the error which follows stands alone."""
        self.bar.leave = False
        self.bar.close()


class TrainingDivergedError(ValueError):
    """PPO's updates left the policy without a valid action distribution (too large a step)."""


def _diverged(policy: ActorCriticPolicy) -> bool:
    """Whether a parameter is no longer finite, or the exploration variance exp(log_std)^2 has
    overflowed to inf or underflowed to 0 (in float32, log_std above about 44 or below -52)."""
    with torch.no_grad():
        variance = policy.log_std.exp() ** 2
        finite = all(bool(torch.isfinite(p).all()) for p in policy.parameters())
        return not finite or not bool(((variance > 0) & torch.isfinite(variance)).all())


def _is_divergence(err: BaseException, policy: ActorCriticPolicy) -> bool:
    """Whether ``err``, raised inside SB3's learn, is a diverged policy. Mid-update, one fails
    in torch's Normal, which checks its arguments ("Expected parameter loc ... to satisfy the
    constraint"); the guard's own error needs no translation."""
    if not isinstance(err, ValueError) or isinstance(err, TrainingDivergedError):
        return False
    return str(err).startswith("Expected parameter") or _diverged(policy)


class _DivergenceGuard(BaseCallback):
    """Stop before each rollout (the first included) if the policy has diverged."""

    def __init__(self, error: Callable[[int], TrainingDivergedError]) -> None:
        super().__init__()
        self.error = error

    def _on_rollout_start(self) -> None:
        if _diverged(self.model.policy):
            raise self.error(self.num_timesteps)

    def _on_step(self) -> bool:
        return True


class _Checkpoint(BaseCallback):
    """Save the policy (with its normalization) atomically every ``every`` timesteps."""

    def __init__(self, every: int, path: Path, snapshot) -> None:
        super().__init__()
        self.every, self.path, self.snapshot = every, path, snapshot
        self._next = every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self.snapshot(self.num_timesteps).save(self.path)
            self._next += self.every
        return True


SB3_HYPERPARAMETERS = (
    "learning_rate",
    "n_steps",
    "batch_size",
    "n_epochs",
    "gamma",
    "gae_lambda",
    "clip_range",
    "ent_coef",
    "vf_coef",
    "max_grad_norm",
    "use_sde",
    "sde_sample_freq",
)
"""The fields of the config's ``[ppo]`` block that are ``PPO``'s own keyword arguments, passed
through as they are (the others build the policy, the VecNormalize and the training loop)."""


def make_model(base: VecEnv, config: Config, seed: int = 0) -> tuple[VecNormalize, PPO]:
    """VecNormalize around ``base`` and the PPO agent on it, with the config's ``[ppo]`` block.

    :func:`train` builds its agent here; so does the training benchmark, for a fair comparison
    of env back-ends under the very same hyperparameters.
    """
    hp = config.ppo
    venv = VecNormalize(
        base,
        norm_obs=hp.normalize_observations,
        norm_reward=hp.normalize_rewards,
        gamma=hp.gamma,
    )
    model = PPO(
        "MlpPolicy",
        venv,
        **{name: getattr(hp, name) for name in SB3_HYPERPARAMETERS},
        policy_kwargs={"log_std_init": hp.log_std_init, "net_arch": list(hp.net_arch)},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    return venv, model


def train(
    scheme: str,
    config: Config,
    seed: int = 0,
    total_timesteps: int | None = None,
    out_dir: str | Path | None = None,
    progress: bool = True,
    checkpoint_every: int | None = None,
    tensorboard: bool = False,
    csv_log: bool = False,
    callback: BaseCallback | Sequence[BaseCallback] = (),
) -> TrainedPolicy:
    """Train PPO for ``scheme`` under ``config`` and return the policy.

    With ``out_dir``, checkpoints go to ``out_dir/<scheme>-checkpoint.zip`` (atomically) and the
    optional TensorBoard / CSV logs to ``out_dir/logs``. ``total_timesteps`` overrides the config.
    ``callback`` is one or more Stable-Baselines3 callbacks (an ``EvalCallback``, an experiment
    tracker, ...), run after ours. A scheme in ``ppo.select_schemes`` evaluates itself as it
    trains and keeps its best policy, restarting under derived seeds if it must
    (:mod:`reverb_twin.agents.selection`); its meta's ``selection`` lists every attempt.
    """
    check_scheme(scheme)
    check_integer("seed", seed, LEGACY_SEED)
    hp = config.ppo
    if total_timesteps is None:
        steps = hp.timesteps_for(scheme)
    else:
        steps = check_integer("total_timesteps", total_timesteps, COUNT)
    if (tensorboard or csv_log) and out_dir is None:
        raise ValueError("TensorBoard or CSV logs need out_dir")
    if tensorboard and importlib.util.find_spec("tensorboard") is None:
        # SB3 would fail deep inside its logger; say what to install before any work starts.
        raise ValueError(
            "TensorBoard logs need the tensorboard package: "
            "pip install -c constraints.txt 'reverb-twin[tensorboard]'"
        )
    run = _TrainingRun(
        scheme,
        config,
        steps,
        None if out_dir is None else Path(out_dir),
        progress,
        checkpoint_every,
        [f for f, on in (("tensorboard", tensorboard), ("csv", csv_log)) if on],
        [callback] if isinstance(callback, BaseCallback) else list(callback),
    )
    if scheme not in hp.select_schemes:
        return run.once(seed)
    attempts: list[Attempt] = []
    for k in range(hp.max_attempts):
        attempt = Attempt(attempt_seed(seed, k), min_success=hp.select_min_success)
        final = run.once(attempt.seed, attempt)
        success, mean_steps = score(final, hp.select_episodes, hp.select_seed)
        attempt.scores.append(
            {"timesteps": final.meta["total_timesteps"], "success": success, "steps": mean_steps}
        )
        if attempt.better(success, mean_steps):
            attempt.best, attempt.best_score = final, (success, mean_steps)
        attempts.append(attempt)
        if attempt.passed:
            break
    chosen = max(attempts, key=lambda a: (a.passed, -a.best_score[1]))
    policy = chosen.best
    policy.meta["selection"] = {
        "every": hp.select_every,
        "episodes": hp.select_episodes,
        "seed": hp.select_seed,
        "min_success": hp.select_min_success,
        "passed": chosen.passed,
        "chosen_attempt": attempts.index(chosen),
        "attempts": [a.record() for a in attempts],
    }
    policy.meta["train_seconds"] = round(sum(run.seconds), 2)
    return policy


class _TrainingRun:
    """One scheme's training settings; :meth:`once` trains from scratch under one seed."""

    def __init__(
        self,
        scheme: str,
        config: Config,
        steps: int,
        out: Path | None,
        progress: bool,
        checkpoint_every: int | None,
        formats: list[str],
        callbacks: list[BaseCallback],
    ) -> None:
        self.scheme, self.config, self.steps, self.out = scheme, config, steps, out
        self.progress, self.checkpoint_every = progress, checkpoint_every
        self.formats, self.callbacks = formats, callbacks
        self.seconds: list[float] = []

    def once(self, seed: int, attempt: Attempt | None = None) -> TrainedPolicy:
        """Train from scratch under ``seed``; with ``attempt``, score and keep the best in it."""
        scheme, config, hp, out = self.scheme, self.config, self.config.ppo, self.out
        # One thread: the networks are tiny, so more threads only add overhead and nondeterminism.
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            base = TwinVecEnv(hp.n_envs, scheme, config)
            base.seed(seed)
            venv, model = make_model(base, config, seed)
            if self.formats:
                model.set_logger(configure(str(out / "logs" / scheme), self.formats))
            started = time.perf_counter()

            def snapshot(done_steps: int) -> TrainedPolicy:
                rms = venv.obs_rms
                dim = base.observation_space.shape[0]
                mean = rms.mean.copy() if hp.normalize_observations else np.zeros(dim)
                var = rms.var.copy() if hp.normalize_observations else np.ones(dim)
                meta = {
                    "seed": seed,
                    "total_timesteps": done_steps,
                    "train_seconds": round(time.perf_counter() - started, 2),
                    "config_fingerprint": config.fingerprint(),
                }
                return policy_from_model(
                    model.policy, scheme, config, mean, var, meta, venv.clip_obs, venv.epsilon
                )

            def diverged(at: int) -> TrainingDivergedError:
                return TrainingDivergedError(
                    f"PPO training of scheme {scheme!r} (seed {seed}) diverged at timestep {at}: "
                    "its weights or its exploration std are no longer finite and positive; try a "
                    f"smaller ppo.learning_rate (now {hp.learning_rate:g}) or ppo.log_std_init "
                    f"(now {hp.log_std_init:g})"
                )

            callbacks: list[BaseCallback] = [_DivergenceGuard(diverged)]
            if hp.curriculum_timesteps and config.plant.parameter_ranges:
                world = base.engine.world
                callbacks.append(MismatchCurriculum(world, config, hp.curriculum_timesteps))
            if self.progress:
                callbacks.append(_ProgressBar(self.steps, f"train {scheme} (seed {seed})"))
            if out is not None and self.checkpoint_every:
                callbacks.append(
                    _Checkpoint(self.checkpoint_every, out / f"{scheme}-checkpoint.zip", snapshot)
                )
            if attempt is not None:
                callbacks.append(
                    SelectBest(
                        attempt, snapshot, hp.select_every, hp.select_episodes, hp.select_seed
                    )
                )
            callbacks += self.callbacks
            try:
                model.learn(total_timesteps=self.steps, callback=CallbackList(callbacks))
            except BaseException as err:
                for callback in callbacks:
                    if isinstance(callback, _ProgressBar):
                        callback.abandon()
                if _is_divergence(err, model.policy):
                    raise diverged(model.num_timesteps) from None
                raise
            self.seconds.append(time.perf_counter() - started)
            return snapshot(model.num_timesteps)
        finally:
            torch.set_num_threads(threads)
