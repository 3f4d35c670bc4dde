"""Variation operators: subtree crossover, subtree mutation and reproduction.

Every child is a valid :class:`schemas.Program` within the operator's depth and size
limits: a child that would be deeper than ``max_depth`` or longer than ``max_tokens`` is
replaced by a copy of its (first) parent, as Koza does. A child is spliced from whole subtrees
of valid programs (:meth:`schemas.Program.splice`), its depth table made from its parents'
(each computed once per program), so it needs no second validation token by token.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

from schemas import Program

from ._draws import Draws
from ._errors import ConfigError
from ._init import grow

__all__ = [
    "KOZA_INTERNAL_RATE",
    "Reproduction",
    "SubtreeCrossover",
    "SubtreeMutation",
    "Variation",
    "choose_point",
]

KOZA_INTERNAL_RATE = 0.9
"""Koza's crossover points: a function node with this probability, else a leaf."""


class Variation(ABC):
    """Breeds one child from ``parents`` programs."""

    parents: int = 1
    """How many parents :meth:`vary` takes."""

    @abstractmethod
    def vary(self, parents: Sequence[Program], draws: Draws) -> Program:
        """One child of ``parents`` (exactly :attr:`parents` of them)."""


class Reproduction(Variation):
    """The child is a copy of its parent."""

    parents = 1

    def vary(self, parents: Sequence[Program], draws: Draws) -> Program:
        (parent,) = parents
        return Program(parent.tokens, parent.pset)

    def __repr__(self) -> str:
        return "Reproduction()"


class _Bounded(Variation):
    """An operator whose children must fit a depth and size limit."""

    def __init__(self, max_depth: int, max_tokens: int) -> None:
        if max_depth < 1 or max_tokens < 1:
            raise ConfigError(f"max_depth {max_depth} and max_tokens {max_tokens} must both be "
                              "at least 1")
        self.max_depth = max_depth
        self.max_tokens = max_tokens

    def _splice(self, parent: Program, start: int, donor: Program,
                donor_start: int) -> Program:
        """``parent`` with the subtree at ``start`` replaced by ``donor``'s at ``donor_start``,
        or ``parent`` itself if the child would not fit the limits."""
        child = parent.splice(start, donor, donor_start)
        if len(child) > self.max_tokens or child.depth > self.max_depth:
            return parent
        return child


class SubtreeCrossover(_Bounded):
    """Koza's subtree crossover, one child: a subtree of the second parent replaces one of the
    first. Each crossover point is a function node with probability ``internal_rate`` (a leaf
    otherwise, or whatever the tree has when it lacks one kind)."""

    parents = 2

    def __init__(self, max_depth: int, max_tokens: int,
                 internal_rate: float = KOZA_INTERNAL_RATE) -> None:
        super().__init__(max_depth, max_tokens)
        if not 0.0 <= internal_rate <= 1.0:
            raise ConfigError(f"internal_rate is {internal_rate}; give a fraction 0..1")
        self.internal_rate = internal_rate

    def vary(self, parents: Sequence[Program], draws: Draws) -> Program:
        receiver, donor = parents
        start = choose_point(receiver, draws, self.internal_rate)
        donor_start = choose_point(donor, draws, self.internal_rate)
        return self._splice(receiver, start, donor, donor_start)

    def __repr__(self) -> str:
        return (f"SubtreeCrossover(max_depth={self.max_depth}, max_tokens={self.max_tokens}, "
                f"internal_rate={self.internal_rate})")


class SubtreeMutation(_Bounded):
    """Koza's subtree mutation: a node chosen uniformly is replaced by a new grow tree of at
    most ``depth`` levels (``internal_rate`` as in crossover when given)."""

    parents = 1

    def __init__(self, depth: int, max_depth: int, max_tokens: int,
                 internal_rate: float | None = None) -> None:
        super().__init__(max_depth, max_tokens)
        if depth < 1:
            raise ConfigError(f"mutation depth is {depth}; give at least 1")
        self.depth = depth
        self.internal_rate = internal_rate

    def vary(self, parents: Sequence[Program], draws: Draws) -> Program:
        (parent,) = parents
        start = choose_point(parent, draws, self.internal_rate)
        subtree = grow(parent.pset, self.depth, draws.rng)
        return self._splice(parent, start, subtree, 0)

    def __repr__(self) -> str:
        return (f"SubtreeMutation(depth={self.depth}, max_depth={self.max_depth}, "
                f"max_tokens={self.max_tokens}, internal_rate={self.internal_rate})")


def choose_point(program: Program, draws: Draws, internal_rate: float | None = None) -> int:
    """Index of a node of ``program``: uniform over all nodes when ``internal_rate`` is None,
    else a function node with probability ``internal_rate`` and a leaf otherwise."""
    if internal_rate is None:
        return draws.below(len(program))
    internal, leaves = program.function_nodes, program.leaf_nodes
    pick_internal = draws.random() < internal_rate
    pool = internal if (pick_internal and internal) or not leaves else leaves
    return pool[draws.below(len(pool))]
