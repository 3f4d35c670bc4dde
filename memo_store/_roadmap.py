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

With ``enter=True`` the goal itself may be unknown: the robot is to *observe* it, so the last
segment ends in the goal and every configuration before it on every segment is known free.
A configuration is observed the same whichever side it is entered from, so a miss needs no
move to the program's virtual position first: when the robot sees the goal along known-free
configurations, the one move that observes it is all there is. With ``step_in`` as well, that
last segment is one servo step of one joint from a known-free neighbour of the goal, so the
robot can collide only where a program's own step would.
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


def segment_cells(a: Sequence[int], b: Sequence[int]) -> list[Config]:
    """Every grid configuration the straight joint-space segment ``a -> b`` passes through:
    those whose open cell ``(c - 1/2, c + 1/2)`` on each joint the line enters, ends included.
    """
    origin = tuple(int(v) for v in a)
    delta = tuple(int(bj) - aj for aj, bj in zip(origin, b, strict=True))
    return [tuple(o + c for o, c in zip(origin, cell, strict=True)) for cell in _pattern(delta)]


@functools.lru_cache(maxsize=1 << 16)
def _steps_of(delta: tuple[int, ...]) -> tuple[tuple[int, ...], ...]:
    """The joints that change cell at each border the line from the origin to ``delta``
    crosses, in order; several at once where it passes a corner or an edge."""
    crossings: dict[float, list[int]] = {}
    for joint, d in enumerate(delta):
        for k in range(abs(d)):
            # equal fractions divide to the same double, so coinciding borders share a key
            crossings.setdefault((2 * k + 1) / (2 * abs(d)), []).append(joint)
    return tuple(tuple(crossings[t]) for t in sorted(crossings))


@functools.lru_cache(maxsize=1 << 16)
def _pattern(delta: tuple[int, ...]) -> tuple[Config, ...]:
    """:func:`segment_cells` from the origin to ``delta`` (cells are translation invariant)."""
    cell = [0] * len(delta)
    cells = [tuple(cell)]
    for joints in _steps_of(delta):
        for joint in joints:
            cell[joint] += 1 if delta[joint] > 0 else -1
        cells.append(tuple(cell))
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
        self._enter = -1
        self._step_in = False
        self._axial = frozenset(self._strides)
        self._coords = [tuple(int(v) - 1 for v in c) for c in np.ndindex(*padded)]

    # indices in the padded copy (a border of unknown cells around the grid) ---------------

    def _flat(self, config: Sequence[int]) -> int:
        return sum((c + 1) * s for c, s in zip(config, self._strides, strict=True))

    def _flat_delta(self, delta: Sequence[int]) -> int:
        return sum(d * s for d, s in zip(delta, self._strides, strict=True))

    def _config(self, flat: int) -> Config:
        return self._coords[flat]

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

    def plan(self, start: Sequence[int], goal: Sequence[int], *, enter: bool = False,
             step_in: bool = False) -> list[Config]:
        """Waypoints from ``start`` (excluded) to ``goal`` (included) joined by usable
        segments; raises :class:`NoPathError` when the known-free configurations do not join
        them. ``start`` itself need not be known free (the robot is there). With ``enter``
        the goal need not be known free either: only the last segment ends in it, and no
        segment passes through it; with ``step_in`` too, that last segment is one servo step
        of one joint (the robot may collide only where a program's own step would)."""
        start, goal = tuple(start), tuple(goal)
        for config in (start, goal):
            if not all(0 <= c < n for c, n in zip(config, self.shape, strict=True)):
                raise NoPathError(f"{list(config)} is outside the grid {list(self.shape)}")
        if start == goal:
            return []
        if not enter and not self.is_free(goal):
            raise NoPathError(f"the goal {list(goal)} is not known to be free")
        self._snapshot()
        s, g = self._flat(start), self._flat(goal)
        self._enter = g if enter else -1
        self._step_in = enter and step_in
        try:
            if self._sees(s, g):
                return [goal]
            chain = self._search(s, g)
            return [self._config(i) for i in self._shorten(chain)[1:]]
        finally:
            self._enter, self._step_in = -1, False

    def _sees(self, a: int, b: int) -> bool:
        """The segment between flat ``a`` and ``b`` passes only known-free cells (a aside;
        b too when it is the goal to enter)."""
        grid = self._grid
        offsets = self._offsets(a, b)
        if b == self._enter:
            if self._step_in:
                return abs(b - a) in self._axial
            offsets = offsets[:-1]
        return all(grid[a + o] for o in offsets)

    def _offsets(self, a: int, b: int) -> tuple[int, ...]:
        coords = self._coords
        delta = tuple(y - x for x, y in zip(coords[a], coords[b], strict=True))
        flat = self._flat_patterns.get(delta)
        if flat is None:
            offsets, here = [], 0
            for joints in _steps_of(delta):
                for joint in joints:
                    here += self._strides[joint] if delta[joint] > 0 else -self._strides[joint]
                offsets.append(here)
            flat = self._flat_patterns[delta] = tuple(offsets)
        return flat

    def _search(self, s: int, g: int) -> list[int]:
        """Lazy Theta*: A* over known-free cells in which a configuration takes its
        discoverer's parent as its own, checked for a usable segment only when it is expanded
        (else it takes its best expanded neighbour); the chain of waypoints s .. g."""
        goal, where = self._config(g), self._coords.__getitem__
        cost = {s: 0.0}
        parent = {s: s}
        done: set[int] = set()
        frontier = [(self._distance(where(s), goal), s)]
        while frontier:
            _, here = heapq.heappop(frontier)
            if here in done:
                continue
            up = parent[here]
            if up != here and not self._sees(up, here):
                # the goal to enter only from where its last move may start
                up, cost[here] = min(((n, cost[n] + self._distance(where(n), where(here)))
                                      for n in self._neighbours(here) if n in done
                                      and (here != self._enter or self._sees(n, here))),
                                     key=lambda pair: pair[1])
                parent[here] = up
            done.add(here)
            if here == g:
                return _unwind(parent, g)
            base, origin = cost[up], where(up)
            for there in self._neighbours(here):
                if there in done:
                    continue
                total = base + self._distance(origin, where(there))
                if total < cost.get(there, math.inf):
                    cost[there] = total
                    parent[there] = up
                    heapq.heappush(frontier, (total + self._distance(where(there), goal), there))
        raise NoPathError(f"no chain of known-free configurations joins "
                          f"{list(self._config(s))} to {list(self._config(g))}")

    def _neighbours(self, here: int) -> list[int]:
        grid, enter = self._grid, self._enter
        return [here + delta for delta, between in self._steps
                if (grid[here + delta] or (here + delta == enter
                                           and (not self._step_in or abs(delta) in self._axial)))
                and all(grid[here + c] for c in between)]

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
