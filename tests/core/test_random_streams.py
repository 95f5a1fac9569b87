"""EpisodeStreams: per-episode random streams drawn in blocks, against a literal reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from reverb_twin.core.random_streams import EpisodeStreams, standard_normal, uniform


class ReferenceStream:
    """One episode's stream, written out literally: two lists of pending numbers, each
    refilled from the episode's Generator a block at a time when a request finds it short."""

    def __init__(self, generator: np.random.Generator, normal_block: int, uniform_block: int):
        self.generator = generator
        self.pending = {"normal": [], "uniform": []}
        self.block = {"normal": normal_block, "uniform": uniform_block}

    def take(self, kind: str, count: int) -> list[float]:
        pending = self.pending[kind]
        while len(pending) < count:
            blocks = -(-(count - len(pending)) // self.block[kind])
            draw = self.generator.standard_normal if kind == "normal" else self.generator.random
            pending.extend(draw(blocks * self.block[kind]).tolist())
        taken, self.pending[kind] = pending[:count], pending[count:]
        return taken


requests = st.lists(
    st.tuples(
        st.sampled_from(["normal", "uniform"]),
        st.tuples(st.integers(1, 4), st.integers(1, 7)),  # the shape of one episode's draw
        st.lists(st.booleans(), min_size=5, max_size=5),  # which of 5 episodes draw
    ),
    max_size=40,
)


@settings(max_examples=60, deadline=None)
@given(requests, st.integers(1, 9), st.integers(1, 5))
def test_streams_equal_the_literal_reference_whatever_the_batch(calls, normal_block, uniform_block):
    seeds = [11, 12, 13, 14, 15]
    streams = EpisodeStreams([np.random.default_rng(s) for s in seeds], normal_block, uniform_block)
    reference = [
        ReferenceStream(np.random.default_rng(s), normal_block, uniform_block) for s in seeds
    ]
    for kind, shape, who in calls:
        rows = np.flatnonzero(who)
        view = streams[rows]
        drawn = view.standard_normal(shape) if kind == "normal" else view.random(shape)
        assert drawn.shape == (len(rows), *shape)
        for pos, i in enumerate(rows):
            expected = reference[i].take(kind, shape[0] * shape[1])
            np.testing.assert_array_equal(drawn[pos].ravel(), expected)


def test_normals_alone_are_the_generators_own_sequence():
    # With no uniforms in between, blocks change nothing: an episode gets its Generator's
    # standard normals in order, whatever the block size and the sizes asked for.
    for block in (1, 3, 256):
        streams = EpisodeStreams([np.random.default_rng(5)], normal_block=block)
        got = np.concatenate([streams.standard_normal((k,))[0] for k in (1, 4, 300, 2, 17)])
        np.testing.assert_array_equal(got, np.random.default_rng(5).standard_normal(got.size))


def test_an_episode_draws_the_same_alone_or_in_any_batch():
    def episode_numbers(seed_of_others: int, size: int, position: int) -> np.ndarray:
        seeds = [seed_of_others + i for i in range(size)]
        seeds[position] = 99
        streams = EpisodeStreams([np.random.default_rng(s) for s in seeds])
        out = []
        for qi in range(50):
            live = np.flatnonzero((np.arange(size) + qi) % 3 != 0) if size > 1 else np.arange(1)
            live = np.union1d(live, [position])
            normal = standard_normal(streams[live], len(live), (2, 3))
            keys = uniform(streams[live], len(live), (4,), -1.0, 2.0)
            row = int(np.flatnonzero(live == position)[0])
            out.append(np.concatenate([normal[row].ravel(), keys[row]]))
        return np.concatenate(out)

    alone = episode_numbers(0, 1, 0)
    np.testing.assert_array_equal(alone, episode_numbers(1, 7, 3))
    np.testing.assert_array_equal(alone, episode_numbers(50, 64, 63))


def test_draws_have_the_right_distributions():
    streams = EpisodeStreams([np.random.default_rng(s) for s in range(20)])
    normal = np.concatenate([streams.standard_normal((7,)).ravel() for _ in range(200)])
    keys = np.concatenate([uniform(streams, 20, (3,), 2.0, 5.0).ravel() for _ in range(200)])
    assert stats.kstest(normal, stats.norm.cdf).pvalue > 1e-3
    assert stats.kstest(keys, stats.uniform(2.0, 3.0).cdf).pvalue > 1e-3
    assert keys.min() >= 2.0 and keys.max() < 5.0
    # Different episodes get different numbers.
    first = streams.standard_normal((5,))
    assert len({row.tobytes() for row in first}) == 20


def test_uniform_of_one_stream_is_generator_uniform():
    streams = EpisodeStreams([np.random.default_rng(3)])
    np.testing.assert_array_equal(
        uniform(streams, 1, (2,), -np.pi, np.pi)[0],
        np.random.default_rng(3).uniform(-np.pi, np.pi, 2),  # Gymnasium's resets draw so
    )


def test_bad_random_sources_are_refused_clearly():
    streams = EpisodeStreams([np.random.default_rng(s) for s in range(3)])
    with pytest.raises(ValueError, match="got 2 random streams for a batch of 3 episodes"):
        standard_normal(streams[:2], 3, (2,))
    with pytest.raises(TypeError, match="Generator or EpisodeStreams, not list"):
        standard_normal([np.random.default_rng(0)], 1, (2,))
    with pytest.raises(ValueError, match=r"block = 0 is out of range: allowed \[1, inf\)"):
        EpisodeStreams([np.random.default_rng(0)], normal_block=0)
