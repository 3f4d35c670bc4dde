"""Random program generation: grow, full, ramped half-and-half and initial populations."""

from __future__ import annotations

import numpy as np
import pytest

from coordinator import ConfigError, full, grow, initial_programs, ramped
from schemas import REACHING, PrimitiveSet, Program


def _draws(method, depth: int, count: int = 500, seed: int = 1, **kwargs) -> list[Program]:
    rng = np.random.default_rng(seed)
    return [method(REACHING, depth, rng, **kwargs) for _ in range(count)]


@pytest.mark.parametrize("depth", [1, 2, 3, 4, 6])
def test_grow_respects_the_depth_limit(depth: int) -> None:
    programs = _draws(grow, depth)
    assert all(p.depth <= depth for p in programs)
    # The limit is reached, not just respected.
    assert max(p.depth for p in programs) == depth


def test_grow_produces_every_function_and_terminal() -> None:
    used = {token for p in _draws(grow, 4, root_function=True) for token in p.tokens}
    assert used == set(REACHING.functions) | set(REACHING.terminals)


def test_grow_with_function_root_never_gives_a_lone_terminal() -> None:
    programs = _draws(grow, 4, root_function=True)
    assert all(p.tokens[0] in REACHING.functions for p in programs)
    # Without the rule most trees would be a lone terminal (12 of 16 primitives).
    plain = _draws(grow, 4)
    assert sum(len(p) == 1 for p in plain) > len(plain) / 2


def test_grow_at_depth_one_is_a_terminal_even_with_function_root() -> None:
    assert all(len(p) == 1 for p in _draws(grow, 1, count=50, root_function=True))


def test_grow_gives_varied_shapes() -> None:
    programs = _draws(grow, 4, root_function=True)
    assert len({p.depth for p in programs}) == 3  # depths 2, 3 and 4
    assert len({p.tokens for p in programs}) > 0.9 * len(programs)


@pytest.mark.parametrize("depth", [1, 2, 3, 4])
def test_full_puts_every_leaf_at_the_limit(depth: int) -> None:
    for program in _draws(full, depth, count=100):
        for token, level in zip(program.tokens, program.depths(), strict=True):
            is_leaf = REACHING.arity(token) == 0
            assert is_leaf == (level == depth)


def test_ramped_spreads_depths_between_the_limits() -> None:
    programs = _draws(ramped, 5, count=400, min_depth=2)
    depths = {p.depth for p in programs}
    assert depths <= {2, 3, 4, 5}
    assert {2, 5} <= depths
    # Half are full trees, whose leaves are all at one depth.
    full_shaped = sum(len({d for t, d in zip(p.tokens, p.depths(), strict=True)
                           if REACHING.arity(t) == 0}) == 1 for p in programs)
    assert full_shaped >= 0.4 * len(programs)


def test_bad_depth_is_refused() -> None:
    with pytest.raises(ConfigError, match="at least 1"):
        grow(REACHING, 0, np.random.default_rng(0))


def test_initial_programs_are_distinct_sized_and_reproducible() -> None:
    first = initial_programs(200, 4, np.random.default_rng(7), max_tokens=30)
    again = initial_programs(200, 4, np.random.default_rng(7), max_tokens=30)
    other = initial_programs(200, 4, np.random.default_rng(8), max_tokens=30)
    assert len(first) == 200
    assert first == again
    assert first != other
    assert len({p.tokens for p in first}) == 200
    assert all(p.depth <= 4 and len(p) <= 30 for p in first)


def test_initial_programs_keep_duplicates_when_too_few_programs_exist() -> None:
    tiny = PrimitiveSet(name="tiny", functions={"NOT": 1}, terminals=("x",))
    programs = initial_programs(5, 2, np.random.default_rng(0), pset=tiny)
    assert [p.tokens for p in programs] == [("NOT", "x")] * 5


def test_initial_programs_refuse_an_impossible_size_limit() -> None:
    with pytest.raises(ConfigError, match="max_tokens"):
        initial_programs(1, 4, np.random.default_rng(0), max_tokens=2)
