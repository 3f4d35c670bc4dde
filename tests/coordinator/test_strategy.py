"""The steady-state strategy: ask/tell order, stopping, state round trips and a real run."""

from __future__ import annotations

import itertools
import math

import msgpack
import numpy as np
import pytest

from coordinator import ConfigError, GPConfig, StateError, SteadyState
from robot_agents import ArmGeometry, parse_world
from schemas import REACHING, Program
from workers import GeometrySource, evaluate

SMALL = GPConfig(population=30, stagnation_generations=math.inf)


def _score(program: Program) -> float:
    """A cheap stand-in fitness with plateaus and improvements: favours shoulder-up moves."""
    return program.tokens.count("Sp") - 0.01 * len(program)


class _Driver:
    """Asks ahead like a pool of workers and tells results back in a shuffled order."""

    def __init__(self, seed: int, in_flight: int = 8) -> None:
        self.rng = np.random.default_rng(seed)
        self.in_flight = in_flight
        self.pending: list[Program] = []
        self.asked: list[tuple[str, ...]] = []

    def run(self, strategy: SteadyState, tells: int) -> None:
        for _ in range(tells):
            while len(self.pending) < self.in_flight:
                program = strategy.ask()
                if program is None:
                    break
                self.pending.append(program)
                self.asked.append(program.tokens)
            program = self.pending.pop(int(self.rng.integers(len(self.pending))))
            strategy.tell(program, _score(program))

    def fork(self) -> _Driver:
        twin = _Driver(0, self.in_flight)
        twin.rng.bit_generator.state = self.rng.bit_generator.state
        twin.pending = list(self.pending)
        return twin


def _through_msgpack(state: dict) -> dict:
    return msgpack.unpackb(msgpack.packb(state), strict_map_key=False)


def test_initial_programs_are_handed_out_first_then_none_until_a_result() -> None:
    strategy = SteadyState(SMALL, seed=1)
    first = [strategy.ask() for _ in range(SMALL.population)]
    assert all(p is not None and p.depth <= SMALL.init_depth for p in first)
    assert all(p.tokens[0] in REACHING.functions for p in first if p is not None)
    assert len({p.tokens for p in first if p is not None}) == SMALL.population
    assert strategy.ask() is None
    assert strategy.best is None
    assert first[0] is not None
    strategy.tell(first[0], 1.0)
    bred = strategy.ask()
    assert bred is not None
    assert strategy.best == (first[0], 1.0)


def test_none_before_any_evaluation_even_with_no_initial_queue_left() -> None:
    strategy = SteadyState(GPConfig(population=1), seed=0)
    assert strategy.ask() is not None
    assert strategy.ask() is None
    assert strategy.ask() is None


def test_population_fills_by_appending_then_stays_full() -> None:
    strategy = SteadyState(SMALL, seed=2)
    driver = _Driver(seed=2)
    driver.run(strategy, 20)
    assert len(strategy.population) == 20
    driver.run(strategy, 200)
    assert len(strategy.population) == SMALL.population
    assert strategy.evaluations == 220
    assert strategy.generations == pytest.approx(220 / SMALL.population)


DISTINCT = GPConfig(population=30, stagnation_generations=math.inf, distinct=True)


def test_the_population_keeps_its_programs_distinct() -> None:
    strategy = SteadyState(DISTINCT, seed=5)
    driver = _Driver(seed=5)
    driver.run(strategy, 40 * DISTINCT.population)
    programs = [p.tokens for p, _ in strategy.population]
    assert len(set(programs)) == len(programs) == DISTINCT.population
    assert any(driver.asked.count(t) > 1 for t in set(driver.asked))  # copies were bred


def test_a_copy_of_a_member_still_counts_for_the_best_and_the_budget() -> None:
    strategy = SteadyState(GPConfig(population=2, stagnation_generations=math.inf,
                                    distinct=True), seed=1)
    first, second = strategy.ask(), strategy.ask()
    assert first is not None and second is not None
    strategy.tell(first, 1.0)
    strategy.tell(second, 2.0)
    strategy.tell(first, 5.0)  # a noisy robot scored the same program higher this time
    assert strategy.evaluations == 3 and strategy.best == (first, 5.0)
    assert sorted(f for _, f in strategy.population) == [1.0, 2.0]  # no second copy


def test_copies_fill_the_population_by_default_as_in_seed_000() -> None:
    strategy = SteadyState(SMALL, seed=5)
    _Driver(seed=5).run(strategy, 40 * SMALL.population)
    programs = [p.tokens for p, _ in strategy.population]
    assert len(set(programs)) < len(programs)


def test_resuming_keeps_the_population_distinct() -> None:
    strategy = SteadyState(DISTINCT, seed=6)
    driver = _Driver(seed=6)
    driver.run(strategy, 5 * DISTINCT.population)
    resumed = SteadyState.from_state(_through_msgpack(strategy.state()), DISTINCT)
    member, fitness = resumed.population[0]
    resumed.tell(member, fitness + 100.0)
    programs = [p.tokens for p, _ in resumed.population]
    assert len(set(programs)) == len(programs)


def test_evolution_improves_the_population() -> None:
    strategy = SteadyState(SMALL, seed=3)
    driver = _Driver(seed=3)
    driver.run(strategy, SMALL.population)
    initial_mean = np.mean([f for _, f in strategy.population])
    driver.run(strategy, 20 * SMALL.population)
    assert np.mean([f for _, f in strategy.population]) > initial_mean + 1
    history = strategy.best_history
    assert [e for e, _ in history] == sorted({e for e, _ in history})
    assert all(a[1] < b[1] for a, b in itertools.pairwise(history))
    assert strategy.best is not None and history[-1][1] == strategy.best[1]


def test_children_respect_the_size_limits() -> None:
    config = GPConfig(population=20, max_depth=6, max_tokens=40,
                      stagnation_generations=math.inf)
    strategy = SteadyState(config, seed=4)
    driver = _Driver(seed=4)
    driver.run(strategy, 1500)
    for tokens in driver.asked[config.population:]:
        program = Program.from_tokens(tokens)
        assert program.depth <= 6 and len(program) <= 40


def test_operator_rates_choose_the_variation() -> None:
    copies_only = GPConfig(population=10, crossover=0.0, reproduction=1.0, mutation=0.0)
    strategy = SteadyState(copies_only, seed=5)
    driver = _Driver(seed=5, in_flight=1)
    driver.run(strategy, 10)
    evaluated = {p.tokens for p, _ in strategy.population}
    children = [strategy.ask() for _ in range(50)]
    assert all(c is not None and c.tokens in evaluated for c in children)
    mutants_only = GPConfig(population=10, crossover=0.0, reproduction=0.0, mutation=1.0)
    strategy = SteadyState(mutants_only, seed=5)
    _Driver(seed=5, in_flight=1).run(strategy, 10)
    evaluated = {p.tokens for p, _ in strategy.population}
    children = [strategy.ask() for _ in range(50)]
    assert sum(c is not None and c.tokens not in evaluated for c in children) > 25


def test_solved_when_the_target_fitness_is_reached() -> None:
    strategy = SteadyState(GPConfig(population=5), seed=0)
    program = strategy.ask()
    assert program is not None
    strategy.tell(program, 999.0)
    assert strategy.stop_reason() is None
    strategy.tell(program, 1000.0)
    assert strategy.stop_reason() == "solved"


def test_budget_stops_after_the_last_allowed_evaluation() -> None:
    strategy = SteadyState(GPConfig(population=5, max_evaluations=7), seed=0)
    program = Program.from_text("Sp")
    for count in range(1, 8):
        assert strategy.stop_reason() is None
        strategy.tell(program, float(count))
    assert strategy.stop_reason() == "budget"


def test_stagnation_clock_starts_after_the_initial_population() -> None:
    config = GPConfig(population=10, stagnation_generations=2.0)
    strategy = SteadyState(config, seed=0)
    program = Program.from_text("Sp")
    strategy.tell(program, 5.0)  # the only improvement, at evaluation 1
    for _ in range(config.population - 1 + 19):
        strategy.tell(program, 1.0)
        assert strategy.stop_reason() is None
    strategy.tell(program, 1.0)  # 20 evaluations after the initial population's 10
    assert strategy.evaluations == 30
    assert strategy.stop_reason() == "stagnation"


def test_an_improvement_restarts_the_stagnation_clock() -> None:
    config = GPConfig(population=10, stagnation_generations=1.5)
    strategy = SteadyState(config, seed=0)
    program = Program.from_text("Sp")
    for _ in range(20):
        strategy.tell(program, 1.0)
    strategy.tell(program, 2.0)  # improvement at evaluation 21
    strategy.tell(program, 2.0)  # equal is not progress
    for _ in range(13):
        strategy.tell(program, 1.0)
        assert strategy.stop_reason() is None
    strategy.tell(program, 1.0)  # evaluation 36 = 21 + 15
    assert strategy.stop_reason() == "stagnation"


def test_a_broken_fitness_ranks_lowest_and_does_not_raise() -> None:
    strategy = SteadyState(GPConfig(population=2), seed=0)
    strategy.tell(Program.from_text("Sp"), float("nan"))
    strategy.tell(Program.from_text("Sm"), -5.0)
    assert strategy.best is not None and strategy.best[1] == -5.0
    strategy.tell(Program.from_text("Ep"), -1.0)  # replaces the NaN one, not the -5
    assert sorted(p.to_text() for p, _ in strategy.population) == ["Ep", "Sm"]


def test_same_seed_same_run_other_seed_other_run() -> None:
    runs = []
    for seed in (5, 5, 6):
        strategy, driver = SteadyState(SMALL, seed=seed), _Driver(seed=0)
        driver.run(strategy, 300)
        runs.append(driver.asked)
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


@pytest.mark.parametrize("snapshot_at", [10, 25, 200])
def test_state_round_trip_through_msgpack_continues_exactly(snapshot_at: int) -> None:
    original, driver = SteadyState(SMALL, seed=7), _Driver(seed=7)
    driver.run(original, snapshot_at)
    state = _through_msgpack(original.state())
    resumed, twin = SteadyState.from_state(state, SMALL), driver.fork()
    assert resumed.state() == state
    driver.asked.clear()
    driver.run(original, 300)
    twin.run(resumed, 300)
    assert twin.asked == driver.asked
    assert resumed.state() == original.state()
    assert resumed.best_history == original.best_history
    assert resumed.best == original.best


def test_state_is_plain_data() -> None:
    strategy, driver = SteadyState(SMALL, seed=8), _Driver(seed=8)
    driver.run(strategy, 50)

    def plain(value: object) -> bool:
        if isinstance(value, dict):
            return all(isinstance(k, str) and plain(v) for k, v in value.items())
        if isinstance(value, list):
            return all(plain(v) for v in value)
        return value is None or type(value) in (str, int, float, bool, bytes)

    assert plain(strategy.state())


def test_resuming_a_bad_state_says_what_is_wrong() -> None:
    strategy = SteadyState(SMALL, seed=9)
    state = strategy.state()
    with pytest.raises(StateError, match="version"):
        SteadyState.from_state({**state, "version": 99}, SMALL)
    with pytest.raises(StateError, match="invalid program"):
        SteadyState.from_state({**state, "queue": [["Sp", "Sm"]]}, SMALL)
    with pytest.raises(StateError, match="population size"):
        big = {**state, "population": [["Sp"]] * 40, "fitnesses": [0.0] * 40}
        SteadyState.from_state(big, SMALL)
    with pytest.raises(StateError, match="does not fit"):
        SteadyState.from_state({k: v for k, v in state.items() if k != "rng"}, SMALL)


@pytest.mark.parametrize(("changes", "fix"), [
    ({"crossover": 0.5}, "add up to 1"),
    ({"mutation": -0.1, "crossover": 1.0}, "between 0 and 1"),
    ({"population": 0}, "population"),
    ({"tournament": 0}, "tournament"),
    ({"init_depth": 13}, "init_depth"),
    ({"max_tokens": 5000}, "max_tokens"),
    ({"replacement": "oldest"}, "worst, tournament"),
    ({"stagnation_generations": 0}, "positive"),
    ({"max_evaluations": 0}, "max_evaluations"),
    ({"target_fitness": float("nan")}, "finite"),
    ({"distinct": "yes"}, "true or false"),
])
def test_config_refuses_nonsense_and_says_the_fix(changes: dict, fix: str) -> None:
    with pytest.raises(ConfigError, match=fix):
        GPConfig(**changes)


def test_default_config_is_seed_table_3() -> None:
    config = GPConfig()
    assert (config.population, config.init_depth, config.tournament) == (200, 4, 7)
    assert (config.crossover, config.reproduction, config.mutation) == (0.8, 0.1, 0.1)
    assert (config.target_fitness, config.stagnation_generations) == (1000.0, 10.0)
    assert not config.distinct  # seed 000's population keeps copies


WORLD = """format 1
image 320 240
base 160 228
target {x:.3f} {y:.3f} 5
start 30 30 30
steps 200
"""


def _reaching_world(goal: tuple[int, int, int]):
    probe = parse_world(WORLD.format(x=0.0, y=0.0))
    x, y = ArmGeometry(probe).points(goal)[-1]
    return parse_world(WORLD.format(x=x, y=y))


@pytest.mark.parametrize("goal", [(33, 27, 33), (5, 55, 50)])  # a few moves away; far away
def test_end_to_end_reaching_on_an_obstacle_free_world(goal) -> None:
    world = _reaching_world(goal)
    source = GeometrySource(ArmGeometry(world))
    config = GPConfig(max_evaluations=5000)
    strategy = SteadyState(config, seed=0)
    while strategy.stop_reason() is None:
        program = strategy.ask()
        assert program is not None
        strategy.tell(program, evaluate(program, source, world.start, world.steps).fitness)
    assert strategy.stop_reason() == "solved"
    assert strategy.best is not None
    best, fitness = strategy.best
    assert fitness == 1000.0
    assert evaluate(best, source, world.start, world.steps).solved
