"""A policy file's actor in numpy: the deterministic actions of Stable-Baselines3's MlpPolicy,
batched, without torch.

A policy file (:mod:`reverb_twin.agents.policy_file`) holds the state dict of the
``ActorCriticPolicy`` that ``PPO("MlpPolicy")`` builds with ``net_arch``, ``use_sde`` and
``log_std_init`` as its only settings, so the rest is SB3's default: a ``Flatten`` features
extractor shared by actor and critic, ``Tanh`` activations, no output squashing
(``squash_output=False``) and a ``Box`` action space of [-1, 1]. For a batch of raw observations
``o`` (B, obs_dim), ``predict(obs, deterministic=True)`` after VecNormalize then computes

    x   = clip((o - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)       (VecNormalize)
    h_0 = x,  h_l = tanh(h_{l-1} W_l^T + b_l)   for each hidden width l of net_arch's ``pi``
    mu  = h_L W_a^T + b_a                                                    (action_net)
    a   = clip(mu, -1, 1)                                                    (the action space)

The mean ``mu`` is the deterministic action of both of SB3's distributions here: the diagonal
Gaussian and gSDE's state-dependent noise (whose ``log_std`` only shapes the exploration noise).
The critic (``value_net``) and ``log_std`` are read, checked and kept for the file, not used.

``x`` is cast to float32, as SB3's ``obs_to_tensor`` does, and the layers run in float32 on the
float32 weights, as torch runs them. Float32 rounding moves either's actions by up to about
2e-6 from the exact ones (measured on the shipped policies), and the two round differently (their
products sum in another order), so this actor agrees with SB3's ``predict`` within that rounding.
Float64 layers would be no closer to SB3 and cost 5x the time (2.2 against 0.4 us per
observation at B = 1000, one BLAS thread), a third of a REVERB Monte Carlo's per-QI cost.

The layers run on blocks of 64 observations (:mod:`reverb_twin.core.row_products`), so an
observation's action is the same in any batch. Computed in the batch it came in, a row's
float32 action changed with the batch's size (by up to 3e-6), and the closed loop turned that
into another episode (run 130 of 200 took 449 steps beside the others, 447 alone). A lone
observation costs 29 instead of 13 us, a batch of 1000 275 instead of 539 us (one BLAS thread).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from reverb_twin.core.row_products import from_blocks, to_blocks

ACTION_BOUND = 1.0
"""Every action lies in [-1, 1] (:func:`reverb_twin.envs.spaces.action_space`)."""


def hidden_widths(net_arch: list[int] | dict[str, list[int]]) -> dict[str, list[int]]:
    """The hidden widths of the actor (``pi``) and the critic (``vf``): SB3 (>= 1.8) reads a
    plain list as the same widths for both."""
    return dict(net_arch) if isinstance(net_arch, dict) else {"pi": net_arch, "vf": net_arch}


def state_dict_shapes(
    obs_dim: int, action_dim: int, architecture: dict[str, Any]
) -> dict[str, tuple[int, ...]]:
    """The keys and shapes of the state dict of SB3's ``ActorCriticPolicy`` for these sizes and
    ``architecture`` (net_arch, use_sde, log_std_init): the MLP extractor's linear layers (at
    even indices; the activations sit between them), the action and value heads, and
    ``log_std``, (latent_pi, action_dim) for gSDE's full std, (action_dim,) otherwise; in SB3's
    order, so that a check names the first key that differs as loading into SB3 did."""
    widths = hidden_widths(architecture["net_arch"])
    latent = {net: ([obs_dim, *widths[net]])[-1] for net in ("pi", "vf")}
    shapes: dict[str, tuple[int, ...]] = {
        "log_std": (latent["pi"], action_dim) if architecture["use_sde"] else (action_dim,)
    }
    for net, name in (("pi", "policy_net"), ("vf", "value_net")):
        for i, (a, b) in enumerate(itertools.pairwise([obs_dim, *widths[net]])):
            shapes[f"mlp_extractor.{name}.{2 * i}.weight"] = (b, a)
            shapes[f"mlp_extractor.{name}.{2 * i}.bias"] = (b,)
    shapes["action_net.weight"] = (action_dim, latent["pi"])
    shapes["action_net.bias"] = (action_dim,)
    shapes["value_net.weight"] = (1, latent["vf"])
    shapes["value_net.bias"] = (1,)
    return shapes


@dataclass(frozen=True)
class NumpyActor:
    """The deterministic actor of a policy file (module doc): its hidden layers ``(W_l, b_l)``,
    the action head ``(W_a, b_a)`` (both as float32) and VecNormalize's frozen statistics."""

    hidden: tuple[tuple[np.ndarray, np.ndarray], ...]
    head: tuple[np.ndarray, np.ndarray]
    obs_mean: np.ndarray
    obs_var: np.ndarray
    clip_obs: float
    epsilon: float

    @classmethod
    def from_weights(
        cls,
        weights: dict[str, np.ndarray],
        obs_mean: np.ndarray,
        obs_var: np.ndarray,
        clip_obs: float,
        epsilon: float,
    ) -> NumpyActor:
        """The actor of a state dict laid out as :func:`state_dict_shapes` says."""
        hidden = []
        for i in itertools.count(0, 2):
            key = f"mlp_extractor.policy_net.{i}"
            if f"{key}.weight" not in weights:
                break
            hidden.append((_f32(weights[f"{key}.weight"]), _f32(weights[f"{key}.bias"])))
        head = (_f32(weights["action_net.weight"]), _f32(weights["action_net.bias"]))
        return cls(tuple(hidden), head, obs_mean, obs_var, float(clip_obs), float(epsilon))

    @property
    def obs_dim(self) -> int:
        """The observation's length, obs_dim."""
        return self.obs_mean.shape[0]

    @property
    def action_dim(self) -> int:
        """The action's length, action_dim (the plant's actions, and eta for REVERB)."""
        return self.head[1].shape[0]

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        """VecNormalize's ``x = clip((o - mean) / sqrt(var + epsilon), +-clip_obs)`` in float64,
        as VecNormalize computes it, then cast to float32 as SB3's ``obs_to_tensor`` does."""
        scaled = (observation - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)

    def mean_action(self, observation: np.ndarray) -> np.ndarray:
        """The unclipped ``mu`` (B, action_dim) of raw observations (B, obs_dim), computed in
        float32 on blocks of rows (module doc) and returned as float64."""
        x = self.normalize(observation)
        h = to_blocks(x)  # every layer one stack of equal products
        for weight, bias in self.hidden:
            h = np.tanh(h @ weight.T + bias)
        weight, bias = self.head
        return from_blocks(h @ weight.T + bias, len(x)).astype(np.float64)

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Deterministic actions ``a = clip(mu, -1, 1)`` (B, action_dim) for raw observations
        (B, obs_dim); one observation (obs_dim,) is a batch of one."""
        return np.clip(self.mean_action(np.atleast_2d(observation)), -ACTION_BOUND, ACTION_BOUND)


def _f32(array: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=np.float32)
