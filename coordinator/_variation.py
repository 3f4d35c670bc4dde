"""Variation operators: subtree crossover, subtree mutation and reproduction.

Every child is a validated :class:`schemas.Program` within the operator's depth and size
limits: a child that would be deeper than ``max_depth`` or longer than ``max_tokens`` is
replaced by a copy of its (first) parent, as Koza does.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from schemas import Program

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
    def vary(self, parents: Sequence[Program], rng: np.random.Generator) -> Program:
        """One child of ``parents`` (exactly :attr:`parents` of them)."""


class Reproduction(Variation):
    """The child is a copy of its parent."""

    parents = 1

    def vary(self, parents: Sequence[Program], rng: np.random.Generator) -> Program:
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

    def _splice(self, parent: Program, depths: list[int], start: int,
                subtree: Sequence[str], subtree_depth: int) -> Program:
        """``parent`` with the subtree at ``start`` replaced, or ``parent`` if it would not fit."""
        end = parent.subtree_end(start)
        size = len(parent) - (end - start) + len(subtree)
        outside = max([*depths[:start], *depths[end:]], default=0)
        depth = max(outside, depths[start] - 1 + subtree_depth)
        if size > self.max_tokens or depth > self.max_depth:
            return parent
        tokens = (*parent.tokens[:start], *subtree, *parent.tokens[end:])
        return Program.from_tokens(tokens, parent.pset)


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

    def vary(self, parents: Sequence[Program], rng: np.random.Generator) -> Program:
        receiver, donor = parents
        start = choose_point(receiver, rng, self.internal_rate)
        donor_start = choose_point(donor, rng, self.internal_rate)
        donor_end = donor.subtree_end(donor_start)
        donor_depths = donor.depths()
        subtree_depth = (max(donor_depths[donor_start:donor_end])
                         - donor_depths[donor_start] + 1)
        return self._splice(receiver, receiver.depths(), start,
                            donor.tokens[donor_start:donor_end], subtree_depth)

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

    def vary(self, parents: Sequence[Program], rng: np.random.Generator) -> Program:
        (parent,) = parents
        start = choose_point(parent, rng, self.internal_rate)
        subtree = grow(parent.pset, self.depth, rng)
        return self._splice(parent, parent.depths(), start, subtree.tokens, subtree.depth)

    def __repr__(self) -> str:
        return (f"SubtreeMutation(depth={self.depth}, max_depth={self.max_depth}, "
                f"max_tokens={self.max_tokens}, internal_rate={self.internal_rate})")


def choose_point(program: Program, rng: np.random.Generator,
                 internal_rate: float | None = None) -> int:
    """Index of a node of ``program``: uniform over all nodes when ``internal_rate`` is None,
    else a function node with probability ``internal_rate`` and a leaf otherwise."""
    if internal_rate is None:
        return int(rng.integers(len(program)))
    arity = program.pset.arity
    internal = [i for i, token in enumerate(program.tokens) if arity(token)]
    leaves = [i for i, token in enumerate(program.tokens) if not arity(token)]
    pick_internal = rng.random() < internal_rate
    pool = internal if (pick_internal and internal) or not leaves else leaves
    return pool[int(rng.integers(len(pool)))]
