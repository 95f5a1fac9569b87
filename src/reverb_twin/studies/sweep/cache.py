"""The sweep's policy cache, ``policies/<fingerprint>.zip``: each policy trained once, reused by
every point whose agent sees and learns the same.

A policy's fingerprint hashes what training depends on: the config sections ``plant``,
``network``, ``twin``, ``agent`` and ``ppo`` (:data:`TRAINING_SECTIONS`), the scheme and the
training seed. The ``channel`` is left out: for most schemes it changes only the watts, which the
agent never sees, so points that differ only in the channel share their policies. Two things of
the channel do change what an agent sees, and are kept: the power limit ``channel.max_power_w``
(which SAs may report, for every scheme), and the whole channel for a scheme whose scheduler
chooses by the SAs' powers (``Scheme.chooses_by_power``: optimal, energy). The manifest records each
cached file's sha256; a file that no longer matches is retrained, never trusted.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from reverb_twin.core.config.schema import Config
from reverb_twin.core.schemes import get_scheme
from reverb_twin.results.atomic import atomic_write_bytes

POLICIES = "policies"
TRAINING_SECTIONS = ("plant", "network", "twin", "agent", "ppo")


def policy_fingerprint(config: Config, scheme: str, seed: int) -> str:
    """sha256 of (the training sections' fingerprint, scheme, seed), 16 hex digits."""
    if get_scheme(scheme).chooses_by_power:
        seen = config.fingerprint((*TRAINING_SECTIONS, "channel"))
    else:
        seen = f"{config.fingerprint(TRAINING_SECTIONS)}:{config.channel.max_power_w}"
    text = f"{seen}:{scheme}:{seed}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def policy_path(folder: Path, fingerprint: str) -> Path:
    """Where the policy of ``fingerprint`` is cached in a sweep folder."""
    return folder / POLICIES / f"{fingerprint}.zip"


def store_policy(
    folder: Path, fingerprint: str, data: bytes, scheme: str, seed: int
) -> dict[str, Any]:
    """Write a trained policy's file atomically; returns its manifest record."""
    path = atomic_write_bytes(policy_path(folder, fingerprint), data)
    return {
        "file": path.relative_to(folder).as_posix(),
        "sha256": hashlib.sha256(data).hexdigest(),
        "scheme": scheme,
        "seed": seed,
    }


def cached_policy(
    folder: Path,
    fingerprint: str,
    records: Mapping[str, Mapping[str, Any]],
    log: Callable[[str], None],
) -> bytes | None:
    """The bytes of a cached policy whose file is the one recorded (sha256); None when it is
    not recorded, or (said through ``log``) missing or changed."""
    record = records.get(fingerprint)
    if record is None:
        return None
    path = policy_path(folder, fingerprint)
    what = f"{record.get('scheme')} seed {record.get('seed')}"
    if not path.is_file():
        log(f"retraining {what}: {path} is missing")
        return None
    data = path.read_bytes()
    if hashlib.sha256(data).hexdigest() != record.get("sha256"):
        log(f"retraining {what}: {path} is not the policy trained here (sha256 differs)")
        return None
    return data
