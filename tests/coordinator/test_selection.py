"""Tournament selection: the winner is the fittest contestant, with the textbook odds."""

from __future__ import annotations

import numpy as np
import pytest

from coordinator import ConfigError, Draws, Tournament

from .conftest import scripted


def _frequencies(size: int, fitnesses: list[float], draws: int, seed: int = 3) -> np.ndarray:
    rng = Draws(np.random.default_rng(seed))
    selection = Tournament(size)
    counts = np.zeros(len(fitnesses))
    for _ in range(draws):
        counts[selection.select(fitnesses, rng)] += 1
    return counts / draws


@pytest.mark.parametrize("size", [1, 2, 7])
def test_winning_odds_follow_the_rank(size: int) -> None:
    n = 10
    # Fitnesses in shuffled order so that the index carries no information.
    fitnesses = list(np.random.default_rng(0).permutation(n).astype(float))
    observed = _frequencies(size, fitnesses, draws=8_000)
    for index, fitness in enumerate(fitnesses):
        better_or_equal = n - sorted(fitnesses, reverse=True).index(fitness)  # n - rank + 1
        expected = (better_or_equal**size - (better_or_equal - 1) ** size) / n**size
        assert observed[index] == pytest.approx(expected, abs=0.02)


def test_size_seven_of_two_hundred_mostly_picks_the_top() -> None:
    fitnesses = [float(i) for i in range(200)]
    observed = _frequencies(7, fitnesses, draws=5_000)
    top_tenth = observed[180:].sum()
    expected = 1 - 0.9**7  # some contestant from the top tenth is drawn
    assert top_tenth == pytest.approx(expected, abs=0.03)
    assert observed[:50].sum() < 0.01  # the bottom quarter almost never wins


def test_tie_goes_to_the_first_drawn_so_ties_are_spread_evenly() -> None:
    observed = _frequencies(3, [5.0, 5.0, 5.0, 1.0], draws=6_000)
    assert observed[3] == pytest.approx(1 / 64, abs=0.01)  # only when drawn three times
    assert observed[:3] == pytest.approx([(1 - 1 / 64) / 3] * 3, abs=0.02)


@pytest.mark.parametrize("drawn, winner", [
    ((2, 0, 1), 2),  # all tied: the first drawn
    ((3, 1, 0), 1),  # the worse one drawn first, then two tied: the first of those
    ((1, 3, 1), 1),  # drawn twice
    ((3, 3, 3), 3),  # only the worst drawn
])
def test_a_tie_goes_to_the_contestant_drawn_first(drawn: tuple[int, ...], winner: int) -> None:
    fitnesses = [5.0, 5.0, 5.0, 1.0]
    draws = scripted(len(fitnesses), *drawn)
    assert Tournament(len(drawn)).select(fitnesses, draws) == winner
    assert draws.pending() == []  # one draw per contestant, no more


def test_a_fitter_contestant_drawn_later_beats_the_tied_ones_before_it() -> None:
    fitnesses = [2.0, 2.0, 7.0, 7.0, 1.0]
    assert Tournament(4).select(fitnesses, scripted(5, 0, 1, 3, 2)) == 3


def test_larger_tournament_than_population_still_works() -> None:
    rng = Draws(np.random.default_rng(0))
    assert {Tournament(50).select([1.0, 2.0], rng) for _ in range(20)} == {1}
    assert Tournament(3).select([4.0], rng) == 0


def test_empty_population_and_bad_size_are_refused() -> None:
    with pytest.raises(ValueError, match="evaluate some first"):
        Tournament(2).select([], Draws(np.random.default_rng(0)))
    with pytest.raises(ConfigError, match="at least 1"):
        Tournament(0)
