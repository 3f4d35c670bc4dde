"""The evolution strategy behind the coordinator: asks hand out programs, tells insert results.

:class:`SteadyState` is asynchronous: results come back in any order and each is inserted on its
own, so a slow robot never holds the others up. It first hands out the initial programs, then
breeds one child per ask from the individuals evaluated so far. Everything it does is a function
of its seed and the sequence of asks and tells, and :meth:`Strategy.state` captures all of it.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import Counter, deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from schemas import REACHING, PrimitiveSet, Program, SchemaError

from ._config import GPConfig
from ._draws import Draws
from ._errors import StateError
from ._init import initial_programs
from ._replacement import replacement_for
from ._selection import Tournament
from ._variation import Reproduction, SubtreeCrossover, SubtreeMutation, Variation

__all__ = ["STOP_REASONS", "SteadyState", "Strategy"]

STOP_REASONS = ("solved", "stagnation", "budget")
"""What :meth:`Strategy.stop_reason` can return besides None."""
HANDED_OUT_KEPT = 4096
"""Programs last handed out that are kept, so that a tell gets back the same object, with the
depth table its breeding made (a cache: no part of the state). A tell does not take its
program out: the same tokens are often handed out again (a copy, or a child that did not fit
the limits and fell back to its parent), and each copy told should find the table too."""
STATE_VERSION = 2
"""Layout version of :meth:`SteadyState.state` (2 added the pending uniform draws)."""
_READABLE_VERSIONS = (1, STATE_VERSION)


class Strategy(ABC):
    """An ask/tell evolution strategy over tree programs."""

    @abstractmethod
    def ask(self) -> Program | None:
        """The next program to evaluate; None when there is nothing to hand out now."""

    @abstractmethod
    def tell(self, program: Program, fitness: float) -> None:
        """Insert one evaluated program (asked before or not); never raises for a valid one."""

    @property
    @abstractmethod
    def best(self) -> tuple[Program, float] | None:
        """The fittest program ever told and its fitness; None before the first tell."""

    @property
    @abstractmethod
    def evaluations(self) -> int:
        """Results told so far."""

    @property
    @abstractmethod
    def generations(self) -> float:
        """Generation-equivalents so far: evaluations / population size."""

    @property
    @abstractmethod
    def best_history(self) -> list[tuple[int, float]]:
        """(evaluations, best fitness) at every strict improvement of the best: the curve."""

    @abstractmethod
    def stop_reason(self) -> str | None:
        """'solved', 'stagnation' or 'budget' once the run should stop, else None."""

    @abstractmethod
    def state(self) -> dict[str, Any]:
        """Everything needed to continue exactly, as msgpack-serialisable plain data."""

    @classmethod
    @abstractmethod
    def from_state(cls, state: dict[str, Any], config: GPConfig, *,
                   pset: PrimitiveSet = REACHING) -> Strategy:
        """The strategy :meth:`state` was taken from, ready to continue where it stood."""


class SteadyState(Strategy):
    """Steady-state tree GP with tournament selection (seed 000, Table 3, by default).

    * The first ``population`` asks return the initial programs (grow, root a function).
    * Later asks pick an operator by the configured rates, select its parent(s) by tournament
      among the evaluated individuals and return the child; None while none is evaluated yet.
      A reproduced child is evaluated again like any other: on a robot the result may differ,
      and through the memo it costs no robot time.
    * A tell appends while fewer than ``population`` individuals are in; after that the
      replacement picks the slot, or discards the child.
    * Stagnation is counted from the end of the initial population's evaluation.
    """

    def __init__(self, config: GPConfig, seed: int, pset: PrimitiveSet = REACHING) -> None:
        self._setup(config, pset, np.random.default_rng(seed))
        self._queue.extend(initial_programs(config.population, config.init_depth, self._rng,
                                            pset=pset, max_tokens=config.max_tokens))

    def _setup(self, config: GPConfig, pset: PrimitiveSet, rng: np.random.Generator) -> None:
        self.config = config
        self.pset = pset
        self._rng = rng
        self._draws = Draws(rng)
        self._selection = Tournament(config.tournament)
        self._replacement = replacement_for(config)
        self._operators: list[tuple[float, Variation]] = [
            (config.crossover, SubtreeCrossover(config.max_depth, config.max_tokens)),
            (config.reproduction, Reproduction()),
            (config.mutation, SubtreeMutation(config.mutation_depth, config.max_depth,
                                              config.max_tokens)),
        ]
        self._queue: deque[Program] = deque()
        self._handed_out: dict[tuple[str, ...], Program] = {}
        self._programs: list[Program] = []
        self._fitnesses: list[float] = []
        self._members: Counter[tuple[str, ...]] = Counter()
        """How many individuals of the population hold each program."""
        self._evaluations = 0
        self._improved_at = 0
        self._best: tuple[Program, float] | None = None
        self._history: list[tuple[int, float]] = []

    # -- ask / tell ---------------------------------------------------------------------------

    def ask(self) -> Program | None:
        if self._queue:
            return self._queue.popleft()
        if not self._programs:
            return None
        operator = self._operator()
        parents = [self._programs[self._selection.select(self._fitnesses, self._draws)]
                   for _ in range(operator.parents)]
        child = operator.vary(parents, self._draws)
        self._handed_out[child.tokens] = child
        if len(self._handed_out) > HANDED_OUT_KEPT:
            del self._handed_out[next(iter(self._handed_out))]  # the oldest
        return child

    def _operator(self) -> Variation:
        draw = self._draws.random()
        total = 0.0
        for rate, operator in self._operators:
            total += rate
            if draw < total:
                return operator
        # Rates add up to 1 only within rounding: the last operator in use takes the rest.
        return next(op for rate, op in reversed(self._operators) if rate > 0)

    def tell(self, program: Program, fitness: float) -> None:
        program = self._handed_out.get(program.tokens, program)
        fitness = _comparable(fitness)
        self._evaluations += 1
        if self._best is None or fitness > self._best[1]:
            self._best = (program, fitness)
            self._improved_at = self._evaluations
            self._history.append((self._evaluations, fitness))
        if self.config.distinct and program.tokens in self._members:
            return
        if len(self._programs) < self.config.population:
            self._insert(len(self._programs), program, fitness)
            return
        slot = self._replacement.slot(self._fitnesses, fitness, self._draws)
        if slot is not None:
            self._insert(slot, program, fitness)

    def _insert(self, slot: int, program: Program, fitness: float) -> None:
        if slot == len(self._programs):
            self._programs.append(program)
            self._fitnesses.append(fitness)
        else:
            leaving = self._programs[slot].tokens
            self._members[leaving] -= 1
            if not self._members[leaving]:
                del self._members[leaving]
            self._programs[slot] = program
            self._fitnesses[slot] = fitness
        self._members[program.tokens] += 1

    # -- progress -----------------------------------------------------------------------------

    @property
    def best(self) -> tuple[Program, float] | None:
        return self._best

    @property
    def evaluations(self) -> int:
        return self._evaluations

    @property
    def generations(self) -> float:
        return self._evaluations / self.config.population

    @property
    def best_history(self) -> list[tuple[int, float]]:
        return list(self._history)

    @property
    def population(self) -> list[tuple[Program, float]]:
        """The evaluated individuals now in the population, with their fitnesses."""
        return list(zip(self._programs, self._fitnesses, strict=True))

    @property
    def pending_initial(self) -> int:
        """Initial programs not yet handed out."""
        return len(self._queue)

    def stop_reason(self) -> str | None:
        config = self.config
        if self._best is not None and self._best[1] >= config.target_fitness:
            return "solved"
        if config.max_evaluations is not None and self._evaluations >= config.max_evaluations:
            return "budget"
        if self._evaluations >= config.population:
            clock_start = max(self._improved_at, config.population)
            window = config.stagnation_generations * config.population
            if self._evaluations - clock_start >= window:
                return "stagnation"
        return None

    # -- state --------------------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        best = None
        if self._best is not None:
            best = {"program": list(self._best[0].tokens), "fitness": self._best[1]}
        return {
            "strategy": "steady-state",
            "version": STATE_VERSION,
            "pset": self.pset.name,
            "population": [list(p.tokens) for p in self._programs],
            "fitnesses": list(self._fitnesses),
            "queue": [list(p.tokens) for p in self._queue],
            "rng": _rng_state(self._rng),
            "draws": self._draws.pending(),
            "evaluations": self._evaluations,
            "improved_at": self._improved_at,
            "best": best,
            "best_history": [[e, f] for e, f in self._history],
        }

    @classmethod
    def from_state(cls, state: dict[str, Any], config: GPConfig, *,
                   pset: PrimitiveSet = REACHING) -> SteadyState:
        """Resume from :meth:`state`; exact continuation needs the same ``config``."""
        try:
            return cls._restore(state, config, pset)
        except StateError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            raise StateError(f"strategy state does not fit: {exc!r}; resume from a state "
                             "written by SteadyState.state()") from exc

    @classmethod
    def _restore(cls, state: dict[str, Any], config: GPConfig,
                 pset: PrimitiveSet) -> SteadyState:
        if (state.get("strategy") != "steady-state"
                or state.get("version") not in _READABLE_VERSIONS):
            raise StateError(f"state is of strategy {state.get('strategy')!r} version "
                             f"{state.get('version')!r}; this reads steady-state versions "
                             f"{', '.join(map(str, _READABLE_VERSIONS))}")
        if state["pset"] != pset.name:
            raise StateError(f"state is of task {state['pset']!r}, not {pset.name!r}; "
                             "resume it with its own primitive set")
        programs = [_program(tokens, pset) for tokens in state["population"]]
        fitnesses = [_comparable(f) for f in state["fitnesses"]]
        if len(programs) != len(fitnesses) or len(programs) > config.population:
            raise StateError(f"state holds {len(programs)} programs and {len(fitnesses)} "
                             f"fitnesses for a population of {config.population}; resume "
                             "with the population size of the run")
        strategy = cls.__new__(cls)
        strategy._setup(config, pset, _rng_from(state["rng"]))
        # Version 1 drew nothing ahead; its runs continue with fresh blocks of draws.
        strategy._draws = Draws(strategy._rng, _uniforms(state.get("draws", [])))
        strategy._programs, strategy._fitnesses = programs, fitnesses
        strategy._members = Counter(p.tokens for p in programs)
        strategy._queue.extend(_program(tokens, pset) for tokens in state["queue"])
        strategy._evaluations = _count(state["evaluations"])
        strategy._improved_at = _count(state["improved_at"])
        if state["best"] is not None:
            best = state["best"]
            strategy._best = (_program(best["program"], pset), _comparable(best["fitness"]))
        strategy._history = [(_count(e), _comparable(f)) for e, f in state["best_history"]]
        return strategy


def _comparable(fitness: float) -> float:
    """A fitness as a float that orders: NaN (a broken evaluation) ranks below everything."""
    value = float(fitness)
    return -math.inf if math.isnan(value) else value


def _uniforms(values: object) -> list[float]:
    if not isinstance(values, list) or not all(
            isinstance(u, float) and 0.0 <= u < 1.0 for u in values):
        raise StateError("state's pending draws must be a list of floats in [0, 1)")
    return values


def _count(value: object) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise StateError(f"expected a count, got {value!r}")
    return value


def _program(tokens: Sequence[object], pset: PrimitiveSet) -> Program:
    try:
        return Program.from_tokens(tokens, pset)
    except SchemaError as exc:
        raise StateError(f"state holds an invalid program: {exc.reason}") from exc


def _rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """numpy's bit generator state with its 128-bit integers as decimal strings (msgpack
    integers stop at 64 bits)."""
    raw = rng.bit_generator.state
    if raw["bit_generator"] != "PCG64":
        raise StateError(f"cannot save a {raw['bit_generator']} generator; use "
                         "numpy.random.default_rng (PCG64)")
    return {"bit_generator": "PCG64",
            "state": {"state": str(raw["state"]["state"]), "inc": str(raw["state"]["inc"])},
            "has_uint32": int(raw["has_uint32"]), "uinteger": int(raw["uinteger"])}


def _rng_from(saved: dict[str, Any]) -> np.random.Generator:
    if saved["bit_generator"] != "PCG64":
        raise StateError(f"state has a {saved['bit_generator']!r} generator; expected PCG64")
    bit_generator = np.random.PCG64()
    bit_generator.state = {
        "bit_generator": "PCG64",
        "state": {"state": int(saved["state"]["state"]), "inc": int(saved["state"]["inc"])},
        "has_uint32": int(saved["has_uint32"]), "uinteger": int(saved["uinteger"]),
    }
    return np.random.Generator(bit_generator)
