"""The memo as a roadmap: chains of straight joint-space moves through known-free configurations.

A robot that must get from where it is to where a program virtually is moves by
position-controlled straight segments in joint space. A segment from ``a`` to ``b`` passes
through every grid configuration whose cell (the unit cube around it) the straight line meets,
corners and edges included; a segment is usable only when all of them are known to be free.

:meth:`Roadmap.plan` searches the known-free grid breadth-first (26-neighbourhood, a diagonal
step allowed only when its whole unit box is known free) with any-angle parents: a newly reached
configuration takes its discoverer's parent as its own whenever that parent sees it along a
usable segment (as in Theta*). The parent chain from the goal back to the start is a chain of
usable segments; a last pass drops every waypoint the one before it can skip. Each segment is
one robot move, so the fewer the better.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from ._errors import NoPathError

__all__ = ["Roadmap", "segment_cells"]

Config = tuple[int, ...]
_EPS = 1e-9


def segment_cells(a: Sequence[int], b: Sequence[int]) -> list[Config]:
    """Every grid configuration the straight joint-space segment ``a -> b`` passes through.

    Cell ``c`` covers ``[c - 1/2, c + 1/2]`` on each joint; a cell only touched at a corner or
    an edge counts (a conservative choice: the arm passes right next to it).
    """
    origin = tuple(int(v) for v in a)
    delta = tuple(int(bj) - aj for aj, bj in zip(origin, b, strict=True))
    return [tuple(o + c for o, c in zip(origin, cell, strict=True)) for cell in _pattern(delta)]


@functools.lru_cache(maxsize=1 << 16)
def _pattern(delta: tuple[int, ...]) -> tuple[Config, ...]:
    """:func:`segment_cells` from the origin to ``delta`` (cells are translation invariant)."""
    zero = tuple(0 for _ in delta)
    # parameters where a coordinate crosses a cell border (a half-integer)
    crossings = sorted({(k + 0.5) / d for d in delta if d
                        for k in (range(d) if d > 0 else range(d, 0))})
    cells: dict[Config, None] = {zero: None}
    previous = 0.0
    for t in [*crossings, 1.0]:
        middle = (previous + t) / 2.0
        cells[tuple(math.floor(middle * d + 0.5) for d in delta)] = None
        if t < 1.0:
            for cell in _touching(delta, t):
                cells[cell] = None
        previous = t
    cells[delta] = None
    return tuple(cells)


def _touching(delta: tuple[int, ...], t: float) -> list[Config]:
    """The cells around the point at parameter ``t`` (both sides of each border it is on)."""
    choices = []
    for d in delta:
        x = t * d
        on_border = abs((x + 0.5) - round(x + 0.5)) < _EPS
        choices.append((round(x - 0.5), round(x + 0.5)) if on_border else (math.floor(x + 0.5),))
    return list(itertools.product(*choices))


class Roadmap:
    """Paths over a live boolean grid of known-free configurations (True = known free)."""

    def __init__(self, free: np.ndarray) -> None:
        self.free = free
        self.shape = tuple(free.shape)
        padded = tuple(n + 2 for n in self.shape)
        self._strides = tuple(int(np.prod(padded[j + 1:])) for j in range(len(padded)))
        offsets = [d for d in itertools.product((-1, 0, 1), repeat=free.ndim) if any(d)]
        self._steps = [(self._flat_delta(d), self._box(d)) for d in offsets]
        self._flat_patterns: dict[Config, tuple[int, ...]] = {}
        self._grid = b""

    # indices in the padded copy (a border of unknown cells around the grid) ---------------

    def _flat(self, config: Sequence[int]) -> int:
        return sum((c + 1) * s for c, s in zip(config, self._strides, strict=True))

    def _flat_delta(self, delta: Sequence[int]) -> int:
        return sum(d * s for d, s in zip(delta, self._strides, strict=True))

    def _config(self, flat: int) -> Config:
        out = []
        for stride in self._strides:
            value, flat = divmod(flat, stride)
            out.append(value - 1)
        return tuple(out)

    def _box(self, delta: tuple[int, ...]) -> tuple[int, ...]:
        """Flat offsets of the unit box corners of a diagonal step (besides its two ends)."""
        moving = [j for j, d in enumerate(delta) if d]
        corners = []
        for bits in itertools.product((0, 1), repeat=len(moving)):
            if 0 < sum(bits) < len(moving):
                corner = [0] * len(delta)
                for j, bit in zip(moving, bits, strict=True):
                    corner[j] = bit * delta[j]
                corners.append(self._flat_delta(corner))
        return tuple(corners)

    def _snapshot(self) -> None:
        self._grid = np.pad(self.free.astype(np.uint8), 1).tobytes()

    # queries ------------------------------------------------------------------------------

    def is_free(self, config: Sequence[int]) -> bool:
        return all(0 <= c < n for c, n in zip(config, self.shape, strict=True)) and bool(
            self.free[tuple(config)])

    def segment_free(self, a: Sequence[int], b: Sequence[int]) -> bool:
        """True when every configuration the segment ``a -> b`` passes is known free."""
        return all(self.is_free(c) for c in segment_cells(a, b))

    def plan(self, start: Sequence[int], goal: Sequence[int]) -> list[Config]:
        """Waypoints from ``start`` (excluded) to ``goal`` (included) joined by usable
        segments; raises :class:`NoPathError` when the known-free configurations do not join
        them. ``start`` itself need not be known free (the robot is there)."""
        start, goal = tuple(start), tuple(goal)
        for config in (start, goal):
            if not all(0 <= c < n for c, n in zip(config, self.shape, strict=True)):
                raise NoPathError(f"{list(config)} is outside the grid {list(self.shape)}")
        if start == goal:
            return []
        if not self.is_free(goal):
            raise NoPathError(f"the goal {list(goal)} is not known to be free")
        self._snapshot()
        s, g = self._flat(start), self._flat(goal)
        if self._sees(s, g):
            return [goal]
        chain = self._search(s, g)
        return [self._config(i) for i in self._shorten(chain)[1:]]

    def _sees(self, a: int, b: int) -> bool:
        """The segment between flat ``a`` and ``b`` passes only known-free cells (a aside)."""
        grid = self._grid
        return all(grid[a + o] for o in self._offsets(a, b))

    def _offsets(self, a: int, b: int) -> tuple[int, ...]:
        ca, cb = self._config(a), self._config(b)
        delta = tuple(y - x for x, y in zip(ca, cb, strict=True))
        flat = self._flat_patterns.get(delta)
        if flat is None:
            flat = tuple(self._flat_delta(c) for c in _pattern(delta) if any(c))
            self._flat_patterns[delta] = flat
        return flat

    def _search(self, s: int, g: int) -> list[int]:
        """Breadth-first over known-free cells with any-angle parents; the chain s .. g."""
        grid = self._grid
        parent = {s: s}
        queue = deque([s])
        while queue:
            here = queue.popleft()
            up = parent[here]
            for delta, box in self._steps:
                there = here + delta
                if there in parent or not grid[there] or not all(grid[here + c] for c in box):
                    continue
                parent[there] = up if up != here and self._sees(up, there) else here
                if there == g:
                    return _unwind(parent, g)
                queue.append(there)
        raise NoPathError(f"no chain of known-free configurations joins "
                          f"{list(self._config(s))} to {list(self._config(g))}")

    def _shorten(self, chain: list[int]) -> list[int]:
        """Jump from each kept waypoint to the farthest later one in plain view."""
        kept = [chain[0]]
        i = 0
        while i < len(chain) - 1:
            i = next(j for j in range(len(chain) - 1, i, -1) if self._sees(chain[i], chain[j])
                     or j == i + 1)
            kept.append(chain[i])
        return kept


def _unwind(parent: dict[int, int], goal: int) -> list[int]:
    chain = [goal]
    while parent[chain[-1]] != chain[-1]:
        chain.append(parent[chain[-1]])
    return chain[::-1]
