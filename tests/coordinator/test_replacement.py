"""Steady-state replacement: which slot a child takes in a full population, or none."""

from __future__ import annotations

import numpy as np
import pytest

from coordinator import (
    Draws,
    GPConfig,
    InverseTournament,
    Replacement,
    ReplaceWorst,
    replacement_for,
)

from .conftest import scripted


def _slots(replacement: Replacement, fitnesses: list[float], child: float, count: int,
           draws: Draws) -> list[int]:
    slots = [replacement.slot(fitnesses, child, draws) for _ in range(count)]
    assert None not in slots
    return [s for s in slots if s is not None]


def test_replace_worst_takes_the_least_fit_slot() -> None:
    rng = np.random.default_rng(0)
    draws = Draws(rng)
    assert ReplaceWorst().slot([5.0, 1.0, 3.0], 2.0, draws) == 1


def test_replace_worst_discards_a_child_worse_than_everyone() -> None:
    assert ReplaceWorst().slot([5.0, 1.0, 3.0], 0.5, Draws(np.random.default_rng(0))) is None


def test_replace_worst_takes_an_equal_child_and_the_first_of_equal_worsts() -> None:
    rng = np.random.default_rng(0)
    draws = Draws(rng)
    assert ReplaceWorst().slot([2.0, 1.0, 1.0], 1.0, draws) == 1


def test_replace_worst_keeps_the_population_worst_from_falling() -> None:
    rng = np.random.default_rng(1)
    draws = Draws(rng)
    fitnesses = list(rng.normal(size=30))
    replacement = ReplaceWorst()
    for child in rng.normal(size=500):
        floor = min(fitnesses)
        slot = replacement.slot(fitnesses, float(child), draws)
        if slot is not None:
            fitnesses[slot] = float(child)
        assert min(fitnesses) >= floor


def test_inverse_tournament_never_displaces_a_fitter_individual() -> None:
    rng = np.random.default_rng(2)
    draws = Draws(rng)
    fitnesses = list(rng.normal(size=50))
    replacement = InverseTournament(4)
    slots = []
    for child in rng.normal(size=2000):
        slot = replacement.slot(fitnesses, float(child), draws)
        assert slot is None or fitnesses[slot] <= child
        slots.append(slot)
    assert None in slots
    assert len({s for s in slots if s is not None}) > 25  # not always the same victim


def test_inverse_tournament_loser_odds_follow_the_rank() -> None:
    rng = np.random.default_rng(3)
    draws = Draws(rng)
    n, size = 10, 3
    fitnesses = [float(i) for i in range(n)]  # index = rank from the bottom
    counts = np.bincount(_slots(InverseTournament(size), fitnesses, 100.0, 8000, draws),
                         minlength=n)
    expected = [((n - i) ** size - (n - i - 1) ** size) / n**size for i in range(n)]
    assert counts / 8000 == pytest.approx(expected, abs=0.02)


@pytest.mark.parametrize("drawn, loser", [
    ((2, 0, 1), 2),  # all tied: the first drawn
    ((3, 1, 0), 1),  # the fitter one drawn first, then two tied: the first of those
    ((0, 3, 0), 0),  # drawn twice
    ((3, 3, 3), 3),  # only the fittest drawn
])
def test_an_inverse_tournament_tie_goes_to_the_contestant_drawn_first(
        drawn: tuple[int, ...], loser: int) -> None:
    fitnesses = [1.0, 1.0, 1.0, 5.0]
    draws = scripted(len(fitnesses), *drawn)
    assert InverseTournament(len(drawn)).slot(fitnesses, 9.0, draws) == loser
    assert draws.pending() == []  # one draw per contestant, no more


def test_an_inverse_tournament_child_equal_to_the_loser_replaces_it() -> None:
    fitnesses = [4.0, 2.0, 2.0, 3.0]
    assert InverseTournament(3).slot(fitnesses, 2.0, scripted(4, 0, 2, 1)) == 2
    assert InverseTournament(3).slot(fitnesses, 1.9, scripted(4, 0, 2, 1)) is None


def test_inverse_tournament_of_one_is_uniform_random_replacement() -> None:
    rng = np.random.default_rng(4)
    draws = Draws(rng)
    counts = np.bincount(_slots(InverseTournament(1), [1.0] * 5, 1.0, 5000, draws), minlength=5)
    assert counts / 5000 == pytest.approx([0.2] * 5, abs=0.03)


def test_empty_population_gives_no_slot() -> None:
    rng = np.random.default_rng(0)
    draws = Draws(rng)
    assert ReplaceWorst().slot([], 1.0, draws) is None
    assert InverseTournament(3).slot([], 1.0, draws) is None


def test_config_names_the_replacement() -> None:
    assert isinstance(replacement_for(GPConfig(replacement="worst")), ReplaceWorst)
    chosen = replacement_for(GPConfig(replacement="tournament", tournament=5))
    assert isinstance(chosen, InverseTournament)
    assert chosen.size == 5
