"""Variation operators: children are valid programs within the limits, made the way Koza does."""

from __future__ import annotations

import numpy as np
import pytest

from coordinator import (
    ConfigError,
    Draws,
    Reproduction,
    SubtreeCrossover,
    SubtreeMutation,
    choose_point,
    full,
    grow,
)
from schemas import REACHING, Program, SchemaError

MAX_DEPTH = 7
MAX_TOKENS = 60


def _pool(rng: np.random.Generator, count: int = 40) -> list[Program]:
    """Parents of many shapes, from a lone terminal to full trees at the depth limit."""
    programs = [grow(REACHING, int(rng.integers(1, MAX_DEPTH + 1)), rng) for _ in range(count)]
    programs += [full(REACHING, 3, rng) for _ in range(5)]
    return [p for p in programs if len(p) <= MAX_TOKENS]


def _check_child(child: Program) -> None:
    assert Program.from_tokens(child.tokens) == child
    assert child.depth <= MAX_DEPTH
    assert len(child) <= MAX_TOKENS


def _splices(receiver: Program, donor: Program) -> set[tuple[str, ...]]:
    """Every child that replacing one subtree of ``receiver`` by one of ``donor`` can give."""
    results = set()
    for i in range(len(receiver)):
        end = receiver.subtree_end(i)
        for j in range(len(donor)):
            sub = donor.tokens[j:donor.subtree_end(j)]
            results.add((*receiver.tokens[:i], *sub, *receiver.tokens[end:]))
    return results


def test_crossover_children_stay_valid_and_within_limits_as_the_pool_evolves() -> None:
    rng = np.random.default_rng(11)
    draws = Draws(rng)
    crossover = SubtreeCrossover(MAX_DEPTH, MAX_TOKENS)
    pool = _pool(rng)
    changed = 0
    for _ in range(3000):
        a, b = (pool[int(i)] for i in rng.integers(len(pool), size=2))
        child = crossover.vary([a, b], draws)
        _check_child(child)
        changed += child != a
        pool[int(rng.integers(len(pool)))] = child  # children become parents
    assert changed > 1500


def test_crossover_child_is_a_splice_of_its_parents_or_a_copy_of_the_first() -> None:
    rng = np.random.default_rng(5)
    draws = Draws(rng)
    crossover = SubtreeCrossover(MAX_DEPTH, MAX_TOKENS)
    pool = _pool(rng, count=20)
    copies = 0
    for _ in range(200):
        a, b = (pool[int(i)] for i in rng.integers(len(pool), size=2))
        child = crossover.vary([a, b], draws)
        copies += child == a
        assert child == a or child.tokens in _splices(a, b)
    assert copies < 200


def test_crossover_copies_the_first_parent_when_the_child_would_be_too_big() -> None:
    rng = np.random.default_rng(2)
    draws = Draws(rng)
    small = Program.from_text("(IF See Sp Sm)")
    big = full(REACHING, 4, rng)
    tight = SubtreeCrossover(max_depth=2, max_tokens=4)
    # Only a leaf of ``big`` fits into a leaf of ``small``; every other splice is refused.
    for _ in range(300):
        child = tight.vary([small, big], draws)
        assert child.depth <= 2 and len(child) <= 4
        assert child == small or child.tokens in _splices(small, big)


def test_crossover_of_lone_terminals_swaps_them() -> None:
    rng = np.random.default_rng(0)
    draws = Draws(rng)
    child = SubtreeCrossover(MAX_DEPTH, MAX_TOKENS).vary(
        [Program.from_text("Sp"), Program.from_text("Wm")], draws)
    assert child.to_text() == "Wm"


def test_crossover_points_are_internal_nine_times_in_ten() -> None:
    rng = np.random.default_rng(4)
    draws = Draws(rng)
    program = Program.from_text("(IF-AND Closer See Sp (IF-NOT HitPT Ep Em))")  # 2 of 8 internal
    points = [choose_point(program, draws, 0.9) for _ in range(4000)]
    internal = sum(REACHING.arity(program.tokens[i]) > 0 for i in points) / len(points)
    assert internal == pytest.approx(0.9, abs=0.02)
    assert set(points) == set(range(len(program)))


def test_uniform_points_cover_every_node_evenly() -> None:
    rng = np.random.default_rng(4)
    draws = Draws(rng)
    program = Program.from_text("(IF-AND Closer See Sp (IF-NOT HitPT Ep Em))")
    counts = np.bincount([choose_point(program, draws) for _ in range(4000)], minlength=8)
    assert counts / 4000 == pytest.approx([1 / 8] * 8, abs=0.025)


def test_mutation_children_stay_valid_and_within_limits() -> None:
    rng = np.random.default_rng(12)
    draws = Draws(rng)
    mutation = SubtreeMutation(depth=4, max_depth=MAX_DEPTH, max_tokens=MAX_TOKENS)
    pool = _pool(rng)
    changed = 0
    for _ in range(3000):
        parent = pool[int(rng.integers(len(pool)))]
        child = mutation.vary([parent], draws)
        _check_child(child)
        changed += child != parent
        pool[int(rng.integers(len(pool)))] = child
    assert changed > 1500


def _is_mutant(child: Program, parent: Program, depth: int) -> bool:
    """Whether ``child`` is ``parent`` with one subtree replaced by a tree of at most ``depth``."""
    for i in range(len(parent)):
        suffix = parent.tokens[parent.subtree_end(i):]
        middle = child.tokens[i:len(child) - len(suffix)]
        if child.tokens[:i] != parent.tokens[:i] or child.tokens[len(child) - len(suffix):] \
                != suffix or not middle:
            continue
        try:
            if Program.from_tokens(middle).depth <= depth:
                return True
        except SchemaError:
            continue
    return False


def test_mutation_replaces_one_subtree_by_a_tree_within_the_mutation_depth() -> None:
    rng = np.random.default_rng(9)
    draws = Draws(rng)
    mutation = SubtreeMutation(depth=2, max_depth=MAX_DEPTH, max_tokens=MAX_TOKENS)
    parent = Program.from_text("(IF-AND Closer See Sp (IF-NOT HitPT Ep Em))")
    children = [mutation.vary([parent], draws) for _ in range(300)]
    assert all(_is_mutant(child, parent, depth=2) for child in children)
    assert len({c.tokens for c in children}) > 100


def test_reproduction_copies() -> None:
    parent = Program.from_text("(IF-OR See Closer Sp (IF HitNT Wm Ep))")
    child = Reproduction().vary([parent], Draws(np.random.default_rng(0)))
    assert child == parent
    assert child.to_text() == parent.to_text()


def test_operators_declare_how_many_parents_they_take() -> None:
    assert SubtreeCrossover(5, 50).parents == 2
    assert SubtreeMutation(2, 5, 50).parents == 1
    assert Reproduction().parents == 1


def test_bad_operator_settings_are_refused() -> None:
    with pytest.raises(ConfigError):
        SubtreeCrossover(0, 50)
    with pytest.raises(ConfigError):
        SubtreeCrossover(5, 50, internal_rate=1.5)
    with pytest.raises(ConfigError):
        SubtreeMutation(0, 5, 50)
