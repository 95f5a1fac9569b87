"""How a PPO policy travels to a worker: the bytes of its safe policy file, with their sha256.

The policy file is the format a policy is checked in (:mod:`reverb_twin.agents.policy_file`),
so it is also the one it travels in: the worker checks what it receives as any load does. A
task carries :class:`PolicyBytes`; the worker loads them once per process and reuses the policy
for its later tasks (the cache is keyed by the digest). The digest is checked at every load, so
bytes damaged on their way are refused, never acted with.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass

from reverb_twin.agents.policy_file import PolicyError, TrainedPolicy, policy_from_bytes

CACHED_POLICIES = 16
"""Policies a process keeps loaded at most (a sweep's tasks may cycle through many)."""

_LOADED: OrderedDict[str, TrainedPolicy] = OrderedDict()
"""This process's loaded policies by their bytes' sha256, the most recently used last."""


@dataclass(frozen=True)
class PolicyBytes:
    """A policy file's bytes, their sha256 (hex) and what errors call them (``name``)."""

    data: bytes
    digest: str
    name: str = "the policy bytes"

    @classmethod
    def of(cls, data: bytes, name: str = "the policy bytes") -> PolicyBytes:
        """The bytes ``data`` with their digest."""
        return cls(data, sha256(data), name)

    @classmethod
    def of_policy(cls, policy: TrainedPolicy) -> PolicyBytes:
        """What carries ``policy``: its policy file's bytes (:meth:`TrainedPolicy.to_bytes`)."""
        return cls.of(policy.to_bytes(), f"the {policy.scheme} policy")

    def load(self) -> TrainedPolicy:
        """The policy, loaded once per process (its scheme and config are not checked here: the
        controller resolver does that). A :class:`PolicyError` when the bytes do not match
        their digest."""
        if sha256(self.data) != self.digest:
            raise PolicyError(
                f"{self.name}: the bytes received are not those sent (their sha256 is not "
                f"{self.digest[:16]}...)"
            )
        policy = _LOADED.get(self.digest)
        if policy is None:
            policy = policy_from_bytes(self.data, name=self.name)
            _LOADED[self.digest] = policy
            while len(_LOADED) > CACHED_POLICIES:
                _LOADED.popitem(last=False)
        _LOADED.move_to_end(self.digest)
        return policy


def sha256(data: bytes) -> str:
    """The sha256 of ``data``, in hex."""
    return hashlib.sha256(data).hexdigest()
