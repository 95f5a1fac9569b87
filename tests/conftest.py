"""Shared fixtures for the digital-twin core tests."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from reverb_twin.core.config.schema import Config
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import MountainCar
from reverb_twin.core.radio.sensors import SensorNetwork, random_network

# Hypothesis draws its examples from a fixed seed, so a run is reproducible like the rest.
settings.register_profile(
    "core",
    derandomize=True,
    deadline=None,
    max_examples=40,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("core")


# 0.1.0's scenario (M = 20, SA noise std U[0.01, 0.1] and U[0.001, 0.01], path loss 2.5), kept
# as configs/low-noise.toml: for the tests about that scenario's own numbers.
LOW_NOISE = Path(str(resources.files("reverb_twin") / "configs" / "low-noise.toml"))
PLAIN_TRAINING = {"ppo.select_schemes": [], "ppo.curriculum_timesteps": 0}
"""PPO without the default's self-evaluation and curriculum: a test's tiny training checks the
mechanics, and self-evaluation would score 100 episodes per attempt, up to three attempts."""
EXACT_MODEL = Path(str(resources.files("reverb_twin") / "configs" / "exact-model.toml"))
"""0.2's default: the twin knows the car's exact model (no drag)."""


@pytest.fixture(scope="session")
def cfg() -> Config:
    return load_config()


@pytest.fixture(scope="session")
def low_noise_cfg() -> Config:
    return load_config(LOW_NOISE)


@pytest.fixture(scope="session")
def plant() -> MountainCar:
    return MountainCar()


@pytest.fixture(scope="session")
def network(cfg: Config) -> SensorNetwork:
    return random_network(cfg)


def random_psd(rng: np.random.Generator, batch: int, k: int, floor: float = 1e-3) -> np.ndarray:
    """Well-conditioned random covariances A A^T + floor I, (batch, k, k), exactly symmetric."""
    a = rng.standard_normal((batch, k, k))
    cov = a @ a.swapaxes(1, 2) + floor * np.eye(k)
    return 0.5 * (cov + cov.swapaxes(1, 2))


def correlated_network(rng: np.random.Generator, m: int, k: int = 2, d: int = 2) -> SensorNetwork:
    """m SAs with dense H (d, k) and non-diagonal noise covariances."""
    H = rng.standard_normal((m, d, k))
    noise = random_psd(rng, m, d, floor=0.05) * 0.01
    return SensorNetwork(H=H, noise_cov=noise, distance=rng.uniform(1.0, 20.0, m))


def qi(twin, true_state, action, eta, rng, index=None):
    """One QI of ``twin`` with the true world in ``true_state``: the world's SAs are read with
    ``rng``, which the scheduler draws from too (as the engine does)."""
    from reverb_twin.core.world import World

    observe = World(twin.plant, twin.network).observer(np.asarray(true_state, float), rng)
    return twin.step(action, eta, observe, rng, index=index)
