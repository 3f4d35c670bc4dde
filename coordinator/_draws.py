"""Cheap uniform draws for the strategy's many small random choices.

A numpy call costs about a microsecond however little it returns, and ``integers(n, size=7)``
about twelve: more than the whole tournament it serves. :class:`Draws` takes uniforms from the
strategy's own :class:`numpy.random.Generator` a block at a time and hands them out one by one.
The unused rest of the block is part of the strategy's state, so a run saved and restored
continues with exactly the draws it would have had.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["Draws"]

BLOCK = 256
"""Uniforms drawn from the generator at a time."""


class Draws:
    """Uniform draws from ``rng``, taken :data:`BLOCK` at a time."""

    def __init__(self, rng: np.random.Generator, pending: Sequence[float] = ()) -> None:
        self.rng = rng
        """The generator the blocks come from (shared with the strategy's other draws)."""
        self._block: list[float] = [float(u) for u in pending]
        self._next = 0

    def random(self) -> float:
        """A uniform float in [0, 1)."""
        if self._next >= len(self._block):
            self._refill()
        value = self._block[self._next]
        self._next += 1
        return value

    def below(self, n: int) -> int:
        """A uniform integer in [0, n); ``n`` at least 1."""
        return int(self.random() * n)

    def indices(self, n: int, count: int) -> list[int]:
        """``count`` uniform integers in [0, n), drawn independently (with replacement)."""
        if self._next + count > len(self._block):
            return [self.below(n) for _ in range(count)]
        start, self._next = self._next, self._next + count
        return [int(u * n) for u in self._block[start:self._next]]

    def pending(self) -> list[float]:
        """The uniforms drawn from the generator but not handed out yet (for the state)."""
        return self._block[self._next:]

    def _refill(self) -> None:
        self._block = self.rng.random(BLOCK).tolist()
        self._next = 0
