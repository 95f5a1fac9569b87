"""Policy files: a trained PPO agent with its normalization statistics and its config.

One zip holds ``model.zip`` (Stable-Baselines3's own format), ``normalization.npz`` (the
observation running mean and variance of VecNormalize) and ``meta.json`` (scheme, the config it
was trained with, training facts). Loading checks that the config is compatible with the one in
use and refuses a mismatch, a corrupted file or a missing one with a clear :class:`PolicyError`.
"""

from __future__ import annotations

import io
import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.atomic import atomic_write_bytes
from reverb_twin.config import SCHEMES, Config, ConfigError, config_from_dict

COMPATIBLE_SECTIONS = ("plant", "network", "twin", "agent")
"""Config sections a policy depends on: the dynamics, what it observes, its action and reward.
The channel (watts only, which the agent never sees) and PPO's own settings may differ."""

FORMAT_VERSION = 1


class PolicyError(ValueError):
    """A policy file is missing, corrupted, or was trained under an incompatible config."""


@dataclass
class TrainedPolicy:
    """A PPO policy ready to act on raw env observations (it normalizes them itself)."""

    scheme: str
    model: Any  # stable_baselines3.PPO
    obs_mean: np.ndarray
    obs_var: np.ndarray
    config: Config
    meta: dict[str, Any] = field(default_factory=dict)
    clip_obs: float = 10.0
    epsilon: float = 1e-8

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        """VecNormalize's observation transform with the frozen training statistics."""
        scaled = (observation - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Deterministic actions (N, action_dim) for a batch of observations (N, obs_dim).

        The network is tiny, so it runs on one torch thread (the caller's setting is restored):
        a pool of threads only adds overhead, up to 100x on a busy machine.
        """
        import torch  # local: keeps `import reverb_twin` light

        obs = self.normalize(np.atleast_2d(observation))
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            actions, _ = self.model.predict(obs, deterministic=True)
        finally:
            torch.set_num_threads(threads)
        return np.clip(actions, -1.0, 1.0)

    def describe(self) -> str:
        steps = self.meta.get("total_timesteps", "?")
        return f"PPO, {steps} timesteps, seed {self.meta.get('seed', '?')}"

    def save(self, path: str | Path) -> Path:
        """Write the policy file atomically (a temp file in the same folder, then rename)."""
        path = Path(path)
        model_bytes = io.BytesIO()
        self.model.save(model_bytes)
        norm_bytes = io.BytesIO()
        np.savez(norm_bytes, mean=self.obs_mean, var=self.obs_var)
        meta = dict(
            self.meta,
            scheme=self.scheme,
            format_version=FORMAT_VERSION,
            config=self.config.to_dict(),
        )
        archive_bytes = io.BytesIO()
        with zipfile.ZipFile(archive_bytes, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("model.zip", model_bytes.getvalue())
            archive.writestr("normalization.npz", norm_bytes.getvalue())
            archive.writestr("meta.json", json.dumps(meta, indent=2))
        atomic_write_bytes(path, archive_bytes.getvalue())
        return path


def config_differences(
    trained: Config, current: Config, sections: tuple[str, ...] = COMPATIBLE_SECTIONS
) -> list[str]:
    """The dotted fields of ``sections`` whose values differ, as 'field: trained -> current'."""
    a, b = trained.to_dict(), current.to_dict()
    return [
        f"{s}.{k}: {a[s][k]!r} -> {b[s][k]!r}" for s in sections for k in a[s] if a[s][k] != b[s][k]
    ]


def load_policy(
    path: str | Path, config: Config | None = None, scheme: str | None = None
) -> TrainedPolicy:
    """Load a policy file; refuse it if its scheme or config does not match the ones given."""
    from stable_baselines3 import PPO  # local: keeps `import reverb_twin` light

    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"policy file {str(path)!r} does not exist")
    try:
        with zipfile.ZipFile(path) as archive:
            meta = json.loads(archive.read("meta.json"))
            norm = np.load(io.BytesIO(archive.read("normalization.npz")))
            obs_mean, obs_var = norm["mean"], norm["var"]
            model_bytes = archive.read("model.zip")
        if not isinstance(meta, dict):
            raise ValueError(f"meta.json holds a {type(meta).__name__}, not an object")
    except (
        zipfile.BadZipFile,
        zlib.error,
        EOFError,
        KeyError,
        json.JSONDecodeError,
        ValueError,
        OSError,
    ) as err:
        raise PolicyError(
            f"policy file {str(path)!r} is corrupted or not a reverb-twin "
            f"policy ({type(err).__name__}: {err})"
        ) from None
    if meta.get("format_version") != FORMAT_VERSION:
        raise PolicyError(
            f"policy file {str(path)!r} has format version "
            f"{meta.get('format_version')!r}; this reverb-twin reads {FORMAT_VERSION}"
        )
    if meta.get("scheme") not in SCHEMES:
        raise PolicyError(
            f"policy file {str(path)!r} is corrupted: it names scheme {meta.get('scheme')!r} "
            f"(allowed {', '.join(SCHEMES)})"
        )
    try:
        trained_config = config_from_dict(meta["config"])
    except (ConfigError, KeyError, TypeError, ValueError, AttributeError) as err:
        raise PolicyError(
            f"policy file {str(path)!r} holds an invalid config ({type(err).__name__}: {err})"
        ) from None
    if scheme is not None and meta.get("scheme") != scheme:
        raise PolicyError(
            f"policy file {str(path)!r} was trained for scheme "
            f"{meta.get('scheme')!r}, not {scheme!r}"
        )
    if config is not None:
        diffs = config_differences(trained_config, config)
        if diffs:
            raise PolicyError(
                f"policy file {str(path)!r} was trained under another config; these fields "
                f"differ (trained -> current): {'; '.join(diffs)}. Retrain with "
                f"`reverb-twin train --scheme {meta.get('scheme')}` under this config."
            )
    try:
        model = PPO.load(io.BytesIO(model_bytes), device="cpu")
    except Exception as err:  # SB3 raises many types for a damaged archive
        raise PolicyError(
            f"policy file {str(path)!r} holds a damaged model ({type(err).__name__}: {err})"
        ) from None
    shape = model.observation_space.shape
    if obs_mean.shape != shape or obs_var.shape != shape:
        raise PolicyError(
            f"policy file {str(path)!r} is corrupted: its normalization statistics (mean "
            f"{obs_mean.shape}, var {obs_var.shape}) do not fit the model's observations {shape}"
        )
    if not (np.all(np.isfinite(obs_mean)) and np.all(np.isfinite(obs_var) & (obs_var >= 0))):
        raise PolicyError(
            f"policy file {str(path)!r} is corrupted: its normalization statistics are not "
            "finite, or a variance is negative"
        )
    return TrainedPolicy(
        scheme=meta["scheme"],
        model=model,
        obs_mean=obs_mean,
        obs_var=obs_var,
        config=trained_config,
        meta=meta,
    )


def shipped_policy_path(scheme: str) -> Path:
    """Where the package keeps the trained policy of ``scheme``."""
    return Path(__file__).parent / "policies" / f"{scheme}.zip"
