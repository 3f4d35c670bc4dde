"""Uniform draws taken in blocks: in range, uniform, and exactly resumable from their state."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from coordinator import Draws, GPConfig, StateError, SteadyState
from schemas import Program

SMALL = GPConfig(population=20, stagnation_generations=math.inf)


def test_draws_are_in_range_and_uniform() -> None:
    draws = Draws(np.random.default_rng(1))
    values = [draws.below(7) for _ in range(7000)]
    values += [i for _ in range(1000) for i in draws.indices(7, 7)]
    assert set(values) == set(range(7))
    counts = np.bincount(values, minlength=7) / len(values)
    assert counts == pytest.approx([1 / 7] * 7, abs=0.01)
    floats = [draws.random() for _ in range(5000)]
    assert min(floats) >= 0.0 and max(floats) < 1.0
    assert np.mean(floats) == pytest.approx(0.5, abs=0.02)


def test_pending_draws_continue_exactly_on_a_copy_of_the_generator() -> None:
    rng = np.random.default_rng(2)
    draws = Draws(rng)
    for _ in range(300):  # into the second block
        draws.below(10)
    pending = msgpack.unpackb(msgpack.packb(draws.pending()))  # as in a checkpoint
    twin_rng = np.random.default_rng()
    twin_rng.bit_generator.state = rng.bit_generator.state
    twin = Draws(twin_rng, pending)
    ahead = [(draws.below(50), draws.random(), *draws.indices(200, 7)) for _ in range(400)]
    assert [(twin.below(50), twin.random(), *twin.indices(200, 7)) for _ in range(400)] == ahead


def _tells(strategy: SteadyState, count: int) -> list[tuple[str, ...]]:
    asked = []
    for _ in range(count):
        program = strategy.ask()
        assert program is not None
        asked.append(program.tokens)
        strategy.tell(program, program.tokens.count("Sp") - 0.01 * len(program))
    return asked


def test_a_state_without_pending_draws_still_resumes() -> None:
    strategy = SteadyState(SMALL, seed=3)
    _tells(strategy, 60)
    state = {**strategy.state(), "version": 1}
    del state["draws"]
    resumed = SteadyState.from_state(state, SMALL)
    children = [Program.from_tokens(tokens) for tokens in _tells(resumed, 40)]
    assert all(len(child) <= SMALL.max_tokens for child in children)


@pytest.mark.parametrize("bad", [[1.5], ["x"], 0.5, [-0.1]])
def test_bad_pending_draws_are_refused(bad: object) -> None:
    state = {**SteadyState(SMALL, seed=4).state(), "draws": bad}
    with pytest.raises(StateError, match="pending draws"):
        SteadyState.from_state(state, SMALL)
