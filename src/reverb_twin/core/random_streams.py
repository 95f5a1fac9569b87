"""Small helpers for Gaussian noise, shared by the plant's process noise and the SAs' noise."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np


def psd_factor(cov: np.ndarray) -> np.ndarray:
    """A matrix L with L L^T = cov, for any symmetric PSD cov (..., n, n), singular ones too."""
    values, vectors = np.linalg.eigh(cov)
    return vectors * np.sqrt(np.clip(values, 0.0, None))[..., None, :]


def symmetrize(matrix: np.ndarray) -> np.ndarray:
    """(A + A^T) / 2 over the last two axes: removes the round-off asymmetry of a covariance."""
    return 0.5 * (matrix + np.swapaxes(matrix, -1, -2))


class EpisodeStreams:
    """One random stream per episode, drawn in blocks so that a batch draws without a Python
    loop over its episodes.

    Episode i owns Generator ``generators[i]``. Its standard normals and its uniforms come from
    two buffers refilled from that Generator a block at a time (``normal_block`` and
    ``uniform_block`` numbers, or as many blocks as one request needs); a draw gathers the next
    numbers of every episode asked at once. When a refill happens depends only on the episode's
    own draws, so an episode's numbers depend on its Generator alone, never on the batch it runs
    in: a Monte Carlo run is reproducible by its index, and a vector env gives the same
    transitions as its sub-envs run one at a time.

    ``streams[index]`` is a view on some episodes (sharing Generators and buffers);
    :func:`standard_normal` and :func:`uniform` draw for every episode of a view.
    """

    def __init__(
        self,
        generators: Sequence[np.random.Generator],
        normal_block: int = 1024,
        uniform_block: int = 64,
    ) -> None:
        self.generators = list(generators)
        n = len(self.generators)
        self._normal = _Buffer(n, normal_block, np.random.Generator.standard_normal)
        self._uniform = _Buffer(n, uniform_block, np.random.Generator.random)
        self.index = np.arange(n)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, index: np.ndarray | Sequence[int] | slice) -> EpisodeStreams:
        view = object.__new__(EpisodeStreams)
        view.generators, view._normal, view._uniform = self.generators, self._normal, self._uniform
        view.index = self.index[index]
        return view

    def standard_normal(self, shape: tuple[int, ...]) -> np.ndarray:
        """Standard normal draws ``(len(self), *shape)``, each row from its episode's stream."""
        return self._normal.take(self.generators, self.index, shape)

    def random(self, shape: tuple[int, ...]) -> np.ndarray:
        """Uniform draws on [0, 1) ``(len(self), *shape)``, each row from its episode's stream."""
        return self._uniform.take(self.generators, self.index, shape)


class _Buffer:
    """Per-episode buffers of one kind of draw: ``values[i, used[i]:filled[i]]`` are episode
    i's next numbers, in the order its Generator produced them."""

    def __init__(
        self, n: int, block: int, draw: Callable[[np.random.Generator, int], np.ndarray]
    ) -> None:
        if block < 1:
            raise ValueError(f"block = {block} is out of range: allowed [1, inf)")
        self.block = block
        self.draw = draw
        self.values = np.empty((n, block))
        self.used = np.zeros(n, dtype=np.int64)
        self.filled = np.zeros(n, dtype=np.int64)

    def take(
        self, generators: list[np.random.Generator], rows: np.ndarray, shape: tuple[int, ...]
    ) -> np.ndarray:
        count = int(np.prod(shape, dtype=np.int64))
        for i in rows[self.filled[rows] - self.used[rows] < count]:
            self._refill(generators[i], int(i), count)
        start = self.used[rows]
        picked = self.values[rows[:, None], start[:, None] + np.arange(count)]
        self.used[rows] = start + count
        return picked.reshape(len(rows), *shape)

    def _refill(self, generator: np.random.Generator, i: int, count: int) -> None:
        left = self.values[i, self.used[i] : self.filled[i]].copy()
        blocks = -(-(count - len(left)) // self.block)  # ceil: what this request needs
        size = len(left) + blocks * self.block
        if size > self.values.shape[1]:
            wider = np.empty((len(self.values), size))
            wider[:, : self.values.shape[1]] = self.values
            self.values = wider
        self.values[i, : len(left)] = left
        self.values[i, len(left) : size] = self.draw(generator, blocks * self.block)
        self.used[i], self.filled[i] = 0, size


RandomSource = np.random.Generator | EpisodeStreams
"""One Generator for the whole batch, or one stream per episode (:class:`EpisodeStreams`)."""


def standard_normal(rng: RandomSource, batch: int, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normal draws of shape ``(batch, *shape)``."""
    if isinstance(rng, np.random.Generator):
        return rng.standard_normal((batch, *shape))
    _check_streams(rng, batch)
    return rng.standard_normal(shape)


def uniform(
    rng: RandomSource, batch: int, shape: tuple[int, ...], low: float = 0.0, high: float = 1.0
) -> np.ndarray:
    """Uniform draws on [low, high) of shape ``(batch, *shape)``."""
    if isinstance(rng, np.random.Generator):
        return rng.uniform(low, high, (batch, *shape))
    _check_streams(rng, batch)
    return low + (high - low) * rng.random(shape)  # Generator.uniform's own formula


def _check_streams(rng: EpisodeStreams, batch: int) -> None:
    if not isinstance(rng, EpisodeStreams):
        raise TypeError(
            f"a random source is a numpy Generator or EpisodeStreams, not {type(rng).__name__}"
        )
    if len(rng) != batch:
        raise ValueError(f"got {len(rng)} random streams for a batch of {batch} episodes")
