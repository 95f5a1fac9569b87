"""The policy transport: a policy travels as its file's bytes and their sha256, is loaded once
per process (the cache keyed by the digest), and bytes that do not match their digest are
refused."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.agents import EnergyPumpingController, transport
from reverb_twin.agents.policy_file import PolicyError, load_policy, shipped_policy_path
from reverb_twin.agents.transport import PolicyBytes, sha256
from reverb_twin.core.loading import load_config
from reverb_twin.simulation.backends import make_backend
from reverb_twin.simulation.montecarlo import run_monte_carlo


@pytest.fixture
def loads(monkeypatch):
    """Every policy_from_bytes call of the transport, by the digest of its bytes; an empty
    cache to start from."""
    monkeypatch.setattr(transport, "_LOADED", type(transport._LOADED)())
    calls: list[str] = []
    real = transport.policy_from_bytes

    def counted(data, *args, **kwargs):
        calls.append(sha256(data))
        return real(data, *args, **kwargs)

    monkeypatch.setattr(transport, "policy_from_bytes", counted)
    return calls


def test_a_policy_is_loaded_once_per_process(loads):
    data = shipped_policy_path("error").read_bytes()
    first = PolicyBytes.of(data, "one name").load()
    again = PolicyBytes.of(data, "another name").load()  # another object: the same digest
    assert again is first and loads == [sha256(data)]
    other = shipped_policy_path("perfect").read_bytes()
    assert PolicyBytes.of(other).load().scheme == "perfect"
    assert loads == [sha256(data), sha256(other)]


def test_the_cache_keeps_the_most_recent_policies(loads, monkeypatch):
    monkeypatch.setattr(transport, "CACHED_POLICIES", 1)
    error, perfect = (
        PolicyBytes.of(shipped_policy_path(s).read_bytes()) for s in ("error", "perfect")
    )
    for policy in (error, error, perfect, error):
        policy.load()
    assert loads == [error.digest, perfect.digest, error.digest]


def test_bytes_that_do_not_match_their_digest_are_refused(loads):
    data = shipped_policy_path("error").read_bytes()
    sent = PolicyBytes.of(data, "the error policy of seed 3")
    assert sent.digest == sha256(data)
    damaged = PolicyBytes(data[:-1] + bytes([data[-1] ^ 1]), sent.digest, sent.name)
    with pytest.raises(PolicyError) as err:
        damaged.load()
    assert str(err.value).startswith("the error policy of seed 3: the bytes received are not")
    assert sent.digest[:16] in str(err.value)
    # Even once the right bytes are cached under that digest.
    sent.load()
    with pytest.raises(PolicyError, match="not those sent"):
        damaged.load()
    assert loads == [sent.digest]


def test_a_policy_on_a_backend_is_loaded_once_for_all_its_chunks(loads):
    config = load_config()
    policy = load_policy(shipped_policy_path("error"), config, "error")
    backend = make_backend("local", workers=1)  # a worker in this process: its cache is ours
    runs = dict(runs=12, seed=4, progress=False, record=(), chunk_runs=4)
    there = run_monte_carlo("error", policy, config, **runs, backend=backend)
    here = run_monte_carlo("error", policy, config, **runs)
    assert len(loads) == 1  # three chunks, one load
    for name, column in here.columns.items():
        assert np.array_equal(column, there.columns[name]), name
    heuristic = EnergyPumpingController("error", config)
    run_monte_carlo("error", heuristic, config, **runs, backend=backend)
    assert len(loads) == 1  # nothing to load
