"""The memo as a roadmap: chains of straight joint-space moves through known-free configurations.

A robot that must get from where it is to where a program virtually is moves by
position-controlled straight segments in joint space. A segment from ``a`` to ``b`` passes
through every grid configuration whose cell (the unit cube around it) the straight line meets,
corners and edges included; a segment is usable only when all of them are known to be free.
:meth:`Roadmap.plan` finds a shortest grid path (26-neighbourhood, a diagonal step allowed only
when its whole unit box is known free) by breadth-first search, then covers it with as few
straight segments as it can, always jumping to the farthest path configuration in plain view.
"""

from __future__ import annotations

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
    a = tuple(int(v) for v in a)
    b = tuple(int(v) for v in b)
    delta = [bj - aj for aj, bj in zip(a, b, strict=True)]
    # parameters where a coordinate crosses a cell border (a half-integer)
    crossings = sorted({(k + 0.5 - aj) / dj
                        for aj, dj in zip(a, delta, strict=True) if dj
                        for k in range(min(aj, aj + dj), max(aj, aj + dj))})
    cells: dict[Config, None] = {a: None}
    previous = 0.0
    for t in [*crossings, 1.0]:
        middle = (previous + t) / 2.0
        cells[tuple(math.floor(aj + middle * dj + 0.5) for aj, dj in zip(a, delta, strict=True))
              ] = None
        if t < 1.0:
            for cell in _touching(a, delta, t):
                cells[cell] = None
        previous = t
    cells[b] = None
    return list(cells)


def _touching(a: Config, delta: list[int], t: float) -> list[Config]:
    """The cells around the point at parameter ``t`` (both sides of each border it is on)."""
    choices = []
    for aj, dj in zip(a, delta, strict=True):
        x = aj + t * dj
        nearest = math.floor(x + 0.5)
        on_border = abs((x + 0.5) - round(x + 0.5)) < _EPS
        choices.append((round(x - 0.5), round(x + 0.5)) if on_border else (nearest,))
    return list(itertools.product(*choices))


class Roadmap:
    """Paths over a live boolean grid of known-free configurations."""

    def __init__(self, free: np.ndarray) -> None:
        self.free = free
        self.shape = free.shape
        self._offsets = [d for d in itertools.product((-1, 0, 1), repeat=free.ndim) if any(d)]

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
        if start == goal:
            return []
        if not self.is_free(goal):
            raise NoPathError(f"the goal {list(goal)} is not known to be free")
        if self._direct(start, goal):
            return [goal]
        return self._pull(self._grid_path(start, goal))

    def _direct(self, a: Config, b: Config) -> bool:
        return all(c == a or self.is_free(c) for c in segment_cells(a, b))

    def _grid_path(self, start: Config, goal: Config) -> list[Config]:
        """Fewest unit steps from start to goal over known-free cells (breadth-first)."""
        parent: dict[Config, Config | None] = {start: None}
        queue = deque([start])
        while queue:
            here = queue.popleft()
            for step in self._steps(here):
                if step in parent:
                    continue
                parent[step] = here
                if step == goal:
                    return _unwind(parent, goal)
                queue.append(step)
        raise NoPathError(f"no chain of known-free configurations joins {list(start)} to "
                          f"{list(goal)}")

    def _steps(self, here: Config) -> list[Config]:
        out = []
        for delta in self._offsets:
            there = tuple(h + d for h, d in zip(here, delta, strict=True))
            if not self.is_free(there):
                continue
            if sum(1 for d in delta if d) > 1 and not self._box_free(here, delta):
                continue
            out.append(there)
        return out

    def _box_free(self, here: Config, delta: tuple[int, ...]) -> bool:
        moving = [j for j, d in enumerate(delta) if d]
        for corner in itertools.product((0, 1), repeat=len(moving)):
            cell = list(here)
            for j, bit in zip(moving, corner, strict=True):
                cell[j] += bit * delta[j]
            if tuple(cell) != here and not self.is_free(cell):
                return False
        return True

    def _pull(self, path: list[Config]) -> list[Config]:
        """Cover the grid path with straight segments, each to the farthest point in view."""
        waypoints: list[Config] = []
        i = 0
        while i < len(path) - 1:
            j = next(j for j in range(len(path) - 1, i, -1) if self._direct(path[i], path[j]))
            waypoints.append(path[j])
            i = j
        return waypoints


def _unwind(parent: dict[Config, Config | None], goal: Config) -> list[Config]:
    path = [goal]
    while (previous := parent[path[-1]]) is not None:
        path.append(previous)
    return path[::-1]
