"""Steady-state replacement: which individual of a full population an evaluated child displaces.

A replacement is a pure function of the population's fitnesses, the child's fitness and the
random draws: it names the slot to overwrite, or None to discard the child.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

from ._config import GPConfig
from ._draws import Draws
from ._errors import ConfigError

__all__ = ["InverseTournament", "ReplaceWorst", "Replacement", "replacement_for"]


class Replacement(ABC):
    """Decides where an evaluated child goes in a full population."""

    @abstractmethod
    def slot(self, fitnesses: Sequence[float], child_fitness: float,
             draws: Draws) -> int | None:
        """Index of ``fitnesses`` to overwrite with the child, or None to discard it."""


class ReplaceWorst(Replacement):
    """The child replaces the least fit individual (the first of equals) if it is at least as
    fit; otherwise it is discarded. The population's worst fitness never decreases."""

    def slot(self, fitnesses: Sequence[float], child_fitness: float,
             draws: Draws) -> int | None:
        if not len(fitnesses):
            return None
        worst = fitnesses.index(min(fitnesses))  # the first of equals
        return worst if child_fitness >= fitnesses[worst] else None

    def __repr__(self) -> str:
        return "ReplaceWorst()"


class InverseTournament(Replacement):
    """``size`` individuals are drawn uniformly with replacement; the child replaces the least
    fit of them (the first drawn of equals) if it is at least as fit, else it is discarded."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ConfigError(f"replacement tournament size is {size}; give at least 1")
        self.size = size

    def slot(self, fitnesses: Sequence[float], child_fitness: float,
             draws: Draws) -> int | None:
        if not len(fitnesses):
            return None
        loser, *others = draws.indices(len(fitnesses), self.size)
        for index in others:
            if fitnesses[index] < fitnesses[loser]:
                loser = index
        return loser if child_fitness >= fitnesses[loser] else None

    def __repr__(self) -> str:
        return f"InverseTournament(size={self.size})"


def replacement_for(config: GPConfig) -> Replacement:
    """The replacement named by ``config.replacement``."""
    if config.replacement == "worst":
        return ReplaceWorst()
    if config.replacement == "tournament":
        return InverseTournament(config.tournament)
    raise ConfigError(f"unknown replacement {config.replacement!r}; use 'worst' or 'tournament'")
