"""The tree-GP parameters of one run (seed 000, Table 3, are the defaults).

Depths follow the project's one convention, that of :attr:`schemas.Program.depth`: the root is at
depth 1, so a lone terminal has depth 1 and ``(IF See Sp Sm)`` has depth 2. Koza counts edges
instead (a lone terminal has depth 0); in his terms the default ``init_depth = 4`` is depth 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas import MAX_PROGRAM_DEPTH, MAX_PROGRAM_TOKENS

from ._errors import ConfigError

__all__ = ["REPLACEMENT_NAMES", "GPConfig"]

REPLACEMENT_NAMES = ("worst", "tournament")
"""Values accepted by :attr:`GPConfig.replacement`."""

_RATE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class GPConfig:
    """Parameters of a steady-state tree-GP run; validated on construction."""

    population: int = 200
    """Individuals kept in the population, programs; also the size of a generation-equivalent."""
    init_depth: int = 4
    """Depth limit of the grow method for the initial programs, levels (root = depth 1)."""
    crossover: float = 0.8
    """Fraction of children bred by subtree crossover, 0..1."""
    reproduction: float = 0.1
    """Fraction of children that are plain copies of a selected parent, 0..1."""
    mutation: float = 0.1
    """Fraction of children bred by subtree mutation, 0..1."""
    tournament: int = 7
    """Individuals drawn (with replacement) for each selection tournament."""
    max_depth: int = 12
    """Deepest child accepted, levels (root = depth 1); a deeper one is replaced by its parent."""
    max_tokens: int = 200
    """Largest child accepted, tokens (tree nodes); a larger one is replaced by its parent."""
    target_fitness: float = 1000.0
    """The run is solved once the best fitness reaches this, fitness units (equation 1: 1000)."""
    stagnation_generations: float = 10.0
    """Stop after this many generation-equivalents without a strict improvement of the best."""
    max_evaluations: int | None = None
    """Evaluation budget, evaluations; None for no budget."""
    mutation_depth: int = 4
    """Depth limit of the random subtree grown by subtree mutation, levels (its root = 1)."""
    distinct: bool = False
    """Keep the population's programs distinct: an evaluated child equal to a member does not
    enter it (its fitness still counts for the best and the stop). A third of a steady-state
    run's children are copies (reproduction, crossover of equal subtrees) that crowd out
    variety; off by default, as seed 000's GP keeps its copies (in-process on C, D and E, 40
    seeds each: 73 of 120 runs solved with it, 64 without)."""
    replacement: str = "tournament"
    """How a child enters a full population: ``tournament`` (it replaces the loser of an
    inverse tournament of :attr:`tournament` individuals, if it is at least as fit) or
    ``worst`` (it replaces the least fit individual, if it is at least as fit). The inverse
    tournament is the default: it keeps a weak but useful individual alive for a while, so the
    population converges less quickly than under replace-worst, which matters when many
    results arrive out of order and each program costs robot time."""

    def __post_init__(self) -> None:
        self._check_sizes()
        self._check_rates()
        self._check_stopping()
        if not isinstance(self.distinct, bool):
            raise ConfigError(f"distinct is {self.distinct!r}; give true or false")
        if self.replacement not in REPLACEMENT_NAMES:
            raise ConfigError(f"replacement is {self.replacement!r}; use one of "
                              f"{', '.join(REPLACEMENT_NAMES)}")

    def _check_sizes(self) -> None:
        _whole("population", self.population, 1, None)
        _whole("tournament", self.tournament, 1, None)
        _whole("max_depth", self.max_depth, 1, MAX_PROGRAM_DEPTH)
        _whole("max_tokens", self.max_tokens, 1, MAX_PROGRAM_TOKENS)
        _whole("init_depth", self.init_depth, 1, self.max_depth)
        _whole("mutation_depth", self.mutation_depth, 1, self.max_depth)

    def _check_rates(self) -> None:
        rates = {"crossover": self.crossover, "reproduction": self.reproduction,
                 "mutation": self.mutation}
        for name, rate in rates.items():
            if not (isinstance(rate, (int, float)) and 0.0 <= rate <= 1.0):
                raise ConfigError(f"{name} rate is {rate!r}; give a fraction between 0 and 1")
        total = sum(rates.values())
        if abs(total - 1.0) > _RATE_TOLERANCE:
            raise ConfigError(f"crossover + reproduction + mutation = {total:g}; the three "
                              "rates are fractions of the children and must add up to 1")

    def _check_stopping(self) -> None:
        if not (isinstance(self.target_fitness, (int, float))
                and math.isfinite(self.target_fitness)):
            raise ConfigError(f"target_fitness is {self.target_fitness!r}; give a finite number")
        stagnation = self.stagnation_generations
        if not (isinstance(stagnation, (int, float)) and stagnation > 0
                and not math.isnan(stagnation)):
            raise ConfigError(f"stagnation_generations is {stagnation!r}; give a positive "
                              "number of generation-equivalents (math.inf never stops)")
        if self.max_evaluations is not None:
            _whole("max_evaluations", self.max_evaluations, 1, None)


def _whole(name: str, value: object, low: int, high: int | None) -> None:
    """Raise ConfigError unless ``value`` is an int in ``low..high``."""
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= low
    if ok and high is not None:
        ok = value <= high  # type: ignore[operator]
    if not ok:
        limit = f"{low}..{high}" if high is not None else f"at least {low}"
        raise ConfigError(f"{name} is {value!r}; give a whole number {limit}")
