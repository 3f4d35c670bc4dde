"""Parent selection: which evaluated individual breeds next."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

from ._draws import Draws
from ._errors import ConfigError

__all__ = ["Selection", "Tournament"]


class Selection(ABC):
    """Picks the index of one parent from the fitnesses of the evaluated individuals."""

    @abstractmethod
    def select(self, fitnesses: Sequence[float], draws: Draws) -> int:
        """Index into ``fitnesses`` (higher is better); ``fitnesses`` is not empty."""


class Tournament(Selection):
    """Koza's tournament: draw ``size`` individuals uniformly with replacement, keep the fittest.

    With distinct fitnesses and ``n`` individuals, the one of rank ``r`` (1 = best) wins with
    probability ``((n - r + 1)**size - (n - r)**size) / n**size``. A tie goes to the
    contestant drawn first.
    """

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ConfigError(f"tournament size is {size}; give at least 1")
        self.size = size

    def select(self, fitnesses: Sequence[float], draws: Draws) -> int:
        if not len(fitnesses):
            raise ValueError("cannot select from an empty population; evaluate some first")
        # Only the contestants' fitnesses are looked at: no copy of the whole population.
        best, *others = draws.indices(len(fitnesses), self.size)
        for index in others:
            if fitnesses[index] > fitnesses[best]:
                best = index
        return best

    def __repr__(self) -> str:
        return f"Tournament(size={self.size})"
