"""The simulator's fast path (closure state, cycle skipping) against the general interpreter."""

from __future__ import annotations

import numpy as np
import pytest

from coordinator import GPConfig, SteadyState, grow
from robot_agents import ArmGeometry, ArmObservation, Config, load_world
from schemas import REACHING, Program
from workers import GeometrySource, evaluate


class PlainSource:
    """The same observations through the general MotionSource path (no fast path)."""

    def __init__(self, geometry: ArmGeometry) -> None:
        self.geometry = geometry

    def begin(self, start: Config) -> ArmObservation:
        return self.geometry.observe(start)

    def move(self, current: Config, target: Config) -> ArmObservation:
        return self.geometry.observe(target)


@pytest.mark.parametrize("env", ["A", "C", "E"])
@pytest.mark.parametrize("budget", [1, 37, 1000])
def test_fast_path_gives_the_general_outcome_and_trace(env: str, budget: int) -> None:
    world = load_world(env)
    geometry = ArmGeometry(world)
    rng = np.random.default_rng(budget)
    for _ in range(60):
        assert_fast_path_is_general(grow(REACHING, 5, rng, root_function=True), geometry,
                                    budget)


def assert_fast_path_is_general(program: Program, geometry: ArmGeometry, budget: int) -> None:
    """The fast path's outcome and trace are the general interpreter's, traced or not."""
    start = geometry.world.start
    fast_trace: list[Config] = []
    plain_trace: list[Config] = []
    fast = evaluate(program, GeometrySource(geometry), start, budget, fast_trace)
    plain = evaluate(program, PlainSource(geometry), start, budget, plain_trace)
    assert fast == plain, program.to_text()
    assert fast_trace == plain_trace, program.to_text()
    assert evaluate(program, GeometrySource(geometry), start, budget) == plain, program.to_text()


def evolved_programs(world_name: str, seed: int, evaluations: int) -> list[Program]:
    """The programs a short steady-state run asks once it is under way (its second half)."""
    world = load_world(world_name)
    source = GeometrySource(ArmGeometry(world))
    strategy = SteadyState(GPConfig(max_evaluations=evaluations), seed)
    asked: list[Program] = []
    while strategy.stop_reason() is None:
        program = strategy.ask()
        assert program is not None
        asked.append(program)
        strategy.tell(program, evaluate(program, source, world.start, world.steps).fitness)
    return list(dict.fromkeys(asked[len(asked) // 2:]))


@pytest.mark.parametrize(("env", "seed"), [("B", 1), ("E", 2)])
def test_fast_path_gives_the_general_outcome_on_evolved_programs(env: str, seed: int) -> None:
    """Bigger programs that drift for most of the budget before they settle into a cycle."""
    world = load_world(env)
    programs = evolved_programs(env, seed, 800)
    geometry = ArmGeometry(world)  # a cold cache: the move tables fill in as the runs go
    assert len(programs) > 100
    for budget in (world.steps, 997):
        for program in programs:
            assert_fast_path_is_general(program, geometry, budget)


@pytest.mark.parametrize("text", ["Sp", "Sm", "Ep", "Em", "Wp", "Wm",
                                  "(IF HitPT Sm (IF HitNT Ep Sp))"])
def test_joint_limits_through_an_observe_put_in_place_of_the_geometrys(text: str) -> None:
    """Without the geometry's move tables the fast path still stops at a joint's range."""
    world = load_world("A")
    geometry = ArmGeometry(world)
    program = Program.from_text(text)
    source = GeometrySource(geometry)
    source.observe = lambda config: geometry.observe(config)  # type: ignore[method-assign]
    for start in [(0, 0, 0), (59, 59, 59), (58, 1, 30), world.start]:
        expected = evaluate(program, PlainSource(geometry), start, 120)
        assert evaluate(program, source, start, 120) == expected, (text, start)


def test_an_observe_put_in_place_of_the_geometrys_sees_every_move() -> None:
    """The fast path reads the cache directly only while observations are the geometry's."""
    world = load_world("A")
    geometry = ArmGeometry(world)
    program = Program.from_text("(IF-NOT HitPT Sp (IF Closer Em Wm))")
    moved: list[Config] = []
    expected = evaluate(program, PlainSource(geometry), world.start, 200, moved)
    seen: list[tuple[int, ...]] = []  # the cache is warm: a bypassed observe sees the start

    def counting(config: Config) -> ArmObservation:
        seen.append(tuple(config))
        return geometry.observe(config)

    source = GeometrySource(geometry)
    source.observe = counting  # type: ignore[method-assign]
    assert evaluate(program, source, world.start, 200) == expected
    assert len(moved) > 1 and set(moved) <= set(seen)
