"""Random programs: Koza's grow, full and ramped half-and-half methods, and initial populations.

Depths count the root as depth 1 (see :mod:`coordinator._config`). Every method returns a
validated :class:`schemas.Program`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from schemas import REACHING, PrimitiveSet, Program

from ._errors import ConfigError

__all__ = ["DUPLICATE_REDRAWS", "full", "grow", "initial_programs", "ramped"]

DUPLICATE_REDRAWS = 10
"""How many times an initial program that duplicates an earlier one is drawn again."""
_OVERSIZE_REDRAWS = 1000

Method = Callable[[PrimitiveSet, int, np.random.Generator], Program]


def grow(pset: PrimitiveSet, depth: int, rng: np.random.Generator, *,
         root_function: bool = False) -> Program:
    """A tree no deeper than ``depth``: each node is any primitive, and a leaf at the limit.

    With ``root_function`` the root is a function (when ``depth > 1``), as in Koza's initial
    populations: otherwise most trees would be a lone terminal, since terminals outnumber
    functions.
    """
    _check_depth(depth)
    functions, terminals = list(pset.functions), list(pset.terminals)
    primitives = functions + terminals
    tokens: list[str] = []

    def node(level: int) -> None:
        if level >= depth:
            choices = terminals
        elif level == 1 and root_function:
            choices = functions
        else:
            choices = primitives
        name = choices[int(rng.integers(len(choices)))]
        tokens.append(name)
        for _ in range(pset.arity(name)):
            node(level + 1)

    node(1)
    return Program.from_tokens(tokens, pset)


def full(pset: PrimitiveSet, depth: int, rng: np.random.Generator) -> Program:
    """A tree whose every leaf is at exactly ``depth``: functions above it, terminals on it."""
    _check_depth(depth)
    functions, terminals = list(pset.functions), list(pset.terminals)
    tokens: list[str] = []

    def node(level: int) -> None:
        choices = terminals if level >= depth else functions
        name = choices[int(rng.integers(len(choices)))]
        tokens.append(name)
        for _ in range(pset.arity(name)):
            node(level + 1)

    node(1)
    return Program.from_tokens(tokens, pset)


def ramped(pset: PrimitiveSet, depth: int, rng: np.random.Generator, *,
           min_depth: int = 2) -> Program:
    """Ramped half-and-half: a depth limit drawn from ``min_depth..depth``, then grow or full."""
    _check_depth(depth)
    low = min(min_depth, depth)
    limit = int(rng.integers(low, depth + 1))
    if rng.random() < 0.5:
        return grow(pset, limit, rng, root_function=True)
    return full(pset, limit, rng)


def _grow_with_function_root(pset: PrimitiveSet, depth: int,
                             rng: np.random.Generator) -> Program:
    return grow(pset, depth, rng, root_function=True)


def initial_programs(count: int, depth: int, rng: np.random.Generator, *,
                     pset: PrimitiveSet = REACHING, max_tokens: int | None = None,
                     method: Method = _grow_with_function_root) -> list[Program]:
    """``count`` random programs of at most ``depth`` levels and ``max_tokens`` tokens.

    A program equal to one drawn before is drawn again, up to :data:`DUPLICATE_REDRAWS` times,
    so that small trees do not fill the population with copies; after that the duplicate is
    kept (a tiny primitive set or depth limit may have too few distinct programs).
    """
    programs: list[Program] = []
    seen: set[tuple[str, ...]] = set()
    for _ in range(count):
        program = _fitting(method, pset, depth, rng, max_tokens)
        for _ in range(DUPLICATE_REDRAWS):
            if program.tokens not in seen:
                break
            program = _fitting(method, pset, depth, rng, max_tokens)
        seen.add(program.tokens)
        programs.append(program)
    return programs


def _fitting(method: Method, pset: PrimitiveSet, depth: int, rng: np.random.Generator,
             max_tokens: int | None) -> Program:
    """One program from ``method`` with at most ``max_tokens`` tokens."""
    for _ in range(_OVERSIZE_REDRAWS):
        program = method(pset, depth, rng)
        if max_tokens is None or len(program) <= max_tokens:
            return program
    raise ConfigError(f"{_OVERSIZE_REDRAWS} random programs of depth {depth} all had more than "
                      f"{max_tokens} tokens; lower init_depth or raise max_tokens")


def _check_depth(depth: int) -> None:
    if depth < 1:
        raise ConfigError(f"depth limit is {depth}; give at least 1 (a lone terminal)")
