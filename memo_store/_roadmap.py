"""The memo as a roadmap: chains of straight joint-space moves through known-free configurations.

A robot that must get from where it is to where a program virtually is moves by
position-controlled straight segments in joint space (a servo controller's timed group move,
every joint arriving together). A segment from ``a`` to ``b`` passes through every grid
configuration whose cell (the open unit cube around it) the straight line enters; a segment is
usable only when all of them are known to be free. Where the line only touches a corner or an
edge between cells, the arm is halfway between the two free configurations on either side, as
it is halfway between the ends of any single servo step.

:meth:`Roadmap.plan` searches the known-free grid breadth-first (26-neighbourhood: one step on
any subset of the joints) with any-angle parents: a newly reached configuration takes its
discoverer's parent as its own whenever that parent sees it along a usable segment (as in
Theta*). The parent chain from the goal back to the start is a chain of usable segments; a last
pass drops every waypoint the one before it can skip. Each segment is one robot move, so the
fewer the better.
"""

from __future__ import annotations

import functools
import heapq
import itertools
import math
from collections.abc import Sequence

import numpy as np

from ._errors import NoPathError

__all__ = ["Roadmap", "segment_cells"]

Config = tuple[int, ...]
_EPS = 1e-9


def segment_cells(a: Sequence[int], b: Sequence[int]) -> list[Config]:
    """Every grid configuration the straight joint-space segment ``a -> b`` passes through:
    those whose open cell ``(c - 1/2, c + 1/2)`` on each joint the line enters, ends included.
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
        # between two consecutive crossings the line stays inside one cell
        if t - previous > _EPS:
            middle = (previous + t) / 2.0
            cells[tuple(math.floor(middle * d + 0.5) for d in delta)] = None
        previous = t
    cells[delta] = None
    return tuple(cells)


class Roadmap:
    """Paths over a live boolean grid of known-free configurations (True = known free)."""

    def __init__(self, free: np.ndarray) -> None:
        self.free = free
        self.shape = tuple(free.shape)
        padded = tuple(n + 2 for n in self.shape)
        self._strides = tuple(int(np.prod(padded[j + 1:])) for j in range(len(padded)))
        offsets = [d for d in itertools.product((-1, 0, 1), repeat=free.ndim) if any(d)]
        self._steps = [(self._flat_delta(d), self._between(d)) for d in offsets]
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

    def _between(self, delta: tuple[int, ...]) -> tuple[int, ...]:
        """Flat offsets of the cells a step passes besides its two ends (none for unit steps;
        kept general so that a step is allowed exactly when its segment is usable)."""
        return tuple(self._flat_delta(c) for c in _pattern(delta) if any(c) and c != delta)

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
        """Theta*: A* over known-free cells where a configuration may take its discoverer's
        parent as its own when that parent sees it; the chain of waypoints s .. g."""
        grid, goal = self._grid, self._config(g)
        cost = {s: 0.0}
        parent = {s: s}
        done: set[int] = set()
        frontier = [(self._distance(self._config(s), goal), s)]
        while frontier:
            _, here = heapq.heappop(frontier)
            if here == g:
                return _unwind(parent, g)
            if here in done:
                continue
            done.add(here)
            up = parent[here]
            for delta, between in self._steps:
                there = here + delta
                if (there in done or not grid[there]
                        or not all(grid[here + c] for c in between)):
                    continue
                where = self._config(there)
                via, base = (up, cost[up]) if up != here and self._sees(up, there) else (
                    here, cost[here])
                total = base + self._distance(self._config(via), where)
                if total < cost.get(there, math.inf):
                    cost[there] = total
                    parent[there] = via
                    heapq.heappush(frontier, (total + self._distance(where, goal), there))
        raise NoPathError(f"no chain of known-free configurations joins "
                          f"{list(self._config(s))} to {list(self._config(g))}")

    @staticmethod
    def _distance(a: Config, b: Config) -> float:
        return math.dist(a, b)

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
