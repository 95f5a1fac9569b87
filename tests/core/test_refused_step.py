"""A step refused for its index changes nothing (issue 18): neither the world, nor the twin's
belief, nor a random stream moves before the refusal."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.envs.vector import episode_streams

N = 3
BAD_INDEX = {
    "empty": ([], "index must name at least one episode"),
    "no episode in a mask": (np.zeros(N, dtype=bool), "index must name at least one episode"),
    "out of range": ([0, N], rf"index must hold episodes in \[0, {N}\)"),
    "negative": ([-1], "index must hold episodes in"),
    "repeated": ([1, 1], "index must not repeat an episode"),
    "not integers": ([0.5], "index must be 1-D episode indices"),
    "2-D": ([[0, 1]], "index must be 1-D episode indices"),
}


def _state(engine: TwinEngine, streams) -> dict:
    twin = engine.twin
    return copy.deepcopy(
        {
            "true_state": engine.true_state,
            "steps": engine.steps,
            "mean": twin.mean,
            "cov": twin.cov,
            "qi": twin.qi,
            "streams": [g.bit_generator.state for g in streams.generators],
            "buffers": [(b.values, b.used, b.filled) for b in (streams._normal, streams._uniform)],
        }
    )


def _assert_same(before: dict, after: dict) -> None:
    for name, value in before.items():
        np.testing.assert_equal(after[name], value, err_msg=name)


@pytest.fixture
def engine():
    config = load_config(overrides={"plant.max_episode_steps": 30})
    engine = TwinEngine(config, "reverb", N)
    streams = episode_streams(5, N)
    engine.reset(np.arange(N), streams)
    engine.step(np.zeros((N, engine.action_dim)), streams)  # not at a fresh start
    return engine, streams


@pytest.mark.parametrize("case", BAD_INDEX)
def test_an_engine_step_refused_for_its_index_changes_nothing(engine, case):
    engine, streams = engine
    index, message = BAD_INDEX[case]
    before = _state(engine, streams)
    n = int(np.sum(index)) if np.asarray(index).dtype == bool else np.size(index)
    with pytest.raises(ValueError, match=message):
        engine.step(np.zeros((n, engine.action_dim)), streams, index)
    _assert_same(before, _state(engine, streams))


@pytest.mark.parametrize("case", BAD_INDEX)
def test_a_twin_step_refused_for_its_index_changes_nothing(engine, case):
    engine, streams = engine
    index, message = BAD_INDEX[case]
    before = _state(engine, streams)
    twin, observe = engine.twin, engine.world.observer(engine.true_state, streams)
    n = int(np.sum(index)) if np.asarray(index).dtype == bool else np.size(index)
    action, eta = np.zeros((n, 1)), np.ones((n, 2))
    with pytest.raises(ValueError, match=message):
        twin.step(action, eta, observe, streams, index=index)
    _assert_same(before, _state(engine, streams))
