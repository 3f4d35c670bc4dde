"""The reaching interpreter: Table 2 of seed 000, the step budget, the terminals and equation 1.

Most tests drive hand-written programs through a scripted motion source whose world is a few
functions of the configuration, and read back which motor commands reached it. The rest run on
the real geometry of an obstacle world, against a plain tree-walking reading of Tables 1 and 2.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from robot_agents import POSITIONS_PER_JOINT, ArmGeometry, ArmObservation, Config, parse_world
from schemas import REACHING, Program
from workers import (
    ON_TARGET_PX,
    SUCCESS_PX,
    ArmBody,
    GeometrySource,
    evaluate,
    fitness_of,
)

START: Config = (30, 30, 30)
MOTOR_NAMES = {(0, 1): "Sp", (0, -1): "Sm", (1, 1): "Ep", (1, -1): "Em", (2, 1): "Wp",
               (2, -1): "Wm"}


def never(config: Config) -> bool:
    return False


def flat(config: Config) -> float:
    return 100.0


@dataclass
class ScriptedSource:
    """A motion source whose world is given as functions of the configuration; records calls."""

    distance: Callable[[Config], float] = flat
    hit: Callable[[Config], bool] = never
    see: Callable[[Config], bool] = lambda config: True
    calls: list[tuple[Any, ...]] = field(default_factory=list)

    def observation(self, config: Config) -> ArmObservation:
        return ArmObservation(config=config, points=((0.0, 0.0),) * 4, hit=self.hit(config),
                              see=self.see(config), distance=self.distance(config))

    def begin(self, start: Config) -> ArmObservation:
        self.calls.append(("begin", start))
        return self.observation(start)

    def move(self, current: Config, target: Config) -> ArmObservation:
        self.calls.append(("move", current, target))
        return self.observation(target)

    def commands(self) -> list[str]:
        """The motor commands that reached the source, as terminal names."""
        names = []
        for call in self.calls:
            if call[0] != "move":
                continue
            _, current, target = call
            joint = next(j for j in range(3) if current[j] != target[j])
            assert abs(target[joint] - current[joint]) == 1
            names.append(MOTOR_NAMES[(joint, target[joint] - current[joint])])
        return names


def run(text: str, source: ScriptedSource, budget: int, start: Config = START) -> Any:
    return evaluate(Program.from_text(text), source, start, budget)


# --- Table 2: laziness -------------------------------------------------------------------------


def test_if_runs_the_second_child_when_the_first_is_true() -> None:
    source = ScriptedSource()
    run("(IF Sp Ep Wp)", source, budget=2)
    assert source.commands() == ["Sp", "Ep"]


def test_if_runs_the_third_child_when_the_first_is_false() -> None:
    source = ScriptedSource(hit=lambda c: c[0] > 30)
    run("(IF Sp Ep Wp)", source, budget=2)
    assert source.commands() == ["Sp", "Wp"]


def test_if_evaluates_no_branch_it_does_not_take() -> None:
    source = ScriptedSource()
    result = run("(IF Closer Sp Wm)", source, budget=1)
    assert source.commands() == ["Wm"]
    assert result.final == (30, 30, 29)


def test_if_and_skips_the_second_condition_when_the_first_is_false() -> None:
    source = ScriptedSource(hit=lambda c: c[0] > 30)
    run("(IF-AND Sp Sm Ep Wp)", source, budget=2)
    assert source.commands() == ["Sp", "Wp"]
    source = ScriptedSource()
    run("(IF-AND Closer Sp Ep Wp)", source, budget=1)
    assert source.commands() == ["Wp"]


def test_if_and_takes_the_third_child_only_when_both_conditions_hold() -> None:
    source = ScriptedSource()
    run("(IF-AND Sp Sm Ep Wp)", source, budget=3)
    assert source.commands() == ["Sp", "Sm", "Ep"]
    source = ScriptedSource(hit=lambda c: c[1] < 30)
    run("(IF-AND Sp Em Ep Wp)", source, budget=3)
    assert source.commands() == ["Sp", "Em", "Wp"]


def test_if_or_skips_the_second_condition_when_the_first_is_true() -> None:
    source = ScriptedSource()
    run("(IF-OR Sp Sm Ep Wp)", source, budget=2)
    assert source.commands() == ["Sp", "Ep"]
    source = ScriptedSource()
    run("(IF-OR See Sp Ep Wp)", source, budget=1)
    assert source.commands() == ["Ep"]


def test_if_or_evaluates_the_second_condition_when_the_first_is_false() -> None:
    source = ScriptedSource(hit=lambda c: c[0] > 30)
    run("(IF-OR Sp Sm Ep Wp)", source, budget=3)
    assert source.commands() == ["Sp", "Sm", "Ep"]
    source = ScriptedSource(hit=lambda c: c[0] != 30)
    run("(IF-OR Sp Sm Ep Wp)", source, budget=3)
    assert source.commands() == ["Sp", "Sm", "Wp"]


def test_if_not_inverts_the_condition() -> None:
    source = ScriptedSource()
    run("(IF-NOT Sp Ep Wp)", source, budget=2)
    assert source.commands() == ["Sp", "Wp"]
    source = ScriptedSource(hit=lambda c: c[0] > 30)
    run("(IF-NOT Sp Ep Wp)", source, budget=2)
    assert source.commands() == ["Sp", "Ep"]
    source = ScriptedSource()
    run("(IF-NOT See Em Wm)", source, budget=1)
    assert source.commands() == ["Wm"]


# --- the budget and re-execution ---------------------------------------------------------------


def test_the_program_is_run_again_from_the_root_until_the_budget_is_used() -> None:
    source = ScriptedSource()
    result = run("Sp", source, budget=5)
    assert source.commands() == ["Sp"] * 5
    assert result.moves == 5
    assert result.final == (35, 30, 30)


def test_state_carries_over_from_one_pass_to_the_next() -> None:
    # Wm brings the hand closer, so the second and later passes take the Closer branch.
    source = ScriptedSource(distance=lambda c: 100.0 - 2.0 * (c[0] - 30) - (30 - c[2]))
    result = run("(IF Closer Sp Wm)", source, budget=4)
    assert source.commands() == ["Wm", "Sp", "Sp", "Sp"]
    assert result.final == (33, 30, 29)


def test_a_pass_stops_midway_when_the_budget_runs_out() -> None:
    source = ScriptedSource()
    result = run("(IF Sp (IF Ep Wp Wm) Sm)", source, budget=4)
    assert source.commands() == ["Sp", "Ep", "Wp", "Sp"]
    assert result.moves == 4


@pytest.mark.parametrize("text", ["Closer", "OnTarget", "(IF See OnTarget HitPT)",
                                  "(IF-AND Farther See Closer HitNT)", "(IF Closer Sp See)"])
def test_a_pass_without_a_motor_command_ends_the_evaluation_at_once(text: str) -> None:
    source = ScriptedSource(distance=lambda c: 42.0)
    result = run(text, source, budget=100)
    assert result.moves == 0
    assert source.calls == [("begin", START)]
    assert result.final == START
    assert result.distance == 42.0
    assert result.fitness == 1000.0 - 42.0
    assert not result.solved


@pytest.mark.parametrize("budget", [1, 3, 17])
def test_failed_moves_against_an_obstacle_use_the_budget(budget: int) -> None:
    source = ScriptedSource(hit=lambda c: c != START)
    result = run("(IF Sp Sp Em)", source, budget=budget)
    assert result.moves == budget
    assert len(source.commands()) == budget
    assert result.final == START


@pytest.mark.parametrize("budget", [1, 3, 17])
def test_failed_moves_at_a_joint_limit_use_the_budget(budget: int) -> None:
    top = POSITIONS_PER_JOINT - 1
    source = ScriptedSource()
    result = run("Sp", source, budget=budget, start=(top, 30, 30))
    assert result.moves == budget
    assert source.commands() == []  # the interpreter knows the limit; nothing is asked
    assert result.final == (top, 30, 30)
    result = run("Wm", ScriptedSource(), budget=budget, start=(30, 30, 0))
    assert (result.moves, result.final) == (budget, (30, 30, 0))


def test_a_move_within_the_limits_is_made() -> None:
    top = POSITIONS_PER_JOINT - 1
    assert run("Sm", ScriptedSource(), budget=1, start=(top, 0, 0)).final == (top - 1, 0, 0)
    assert run("Ep", ScriptedSource(), budget=1, start=(0, top - 1, 0)).final == (0, top, 0)


# --- the terminals -----------------------------------------------------------------------------


def body(source: ScriptedSource, start: Config = START, budget: int = 100) -> ArmBody:
    return ArmBody(source, start, budget)


def test_a_joint_limit_move_fails_without_a_hit() -> None:
    arm = body(ScriptedSource(), start=(0, 30, POSITIONS_PER_JOINT - 1))
    t = arm.terminals()
    assert t["Sm"]() is False
    assert (t["HitNT"](), t["HitPT"]()) == (False, False)
    assert t["Wp"]() is False
    assert (t["HitNT"](), t["HitPT"]()) == (False, False)
    assert arm.steps == 2
    # at the program level: the failed Sm leads to the HitNT-false branch
    source = ScriptedSource()
    run("(IF Sm Ep (IF HitNT Wp Wm))", source, budget=2, start=(0, 30, 30))
    assert source.commands() == ["Wm"]
    source = ScriptedSource(hit=lambda c: c[0] < 5)
    run("(IF Sm Ep (IF HitNT Wp Wm))", source, budget=2, start=(5, 30, 30))
    assert source.commands() == ["Sm", "Wp"]


@pytest.mark.parametrize("name", ["Sp", "Ep", "Wp"])
def test_a_clockwise_hit_leaves_the_arm_in_place_and_sets_only_hit_pt(name: str) -> None:
    source = ScriptedSource(hit=lambda c: max(c) > 30)
    arm = body(source)
    t = arm.terminals()
    assert t[name]() is False
    assert tuple(arm.config) == START
    assert (t["HitPT"](), t["HitNT"]()) == (True, False)
    assert (t["Closer"](), t["Farther"]()) == (False, False)
    assert t["Sm"]() is True          # a counterclockwise move does not clear HitPT
    assert (t["HitPT"](), t["HitNT"]()) == (True, False)
    assert t["Sp"]() is True          # back to 30: the next clockwise move clears it
    assert (t["HitPT"](), t["HitNT"]()) == (False, False)


@pytest.mark.parametrize("name", ["Sm", "Em", "Wm"])
def test_a_counterclockwise_hit_leaves_the_arm_in_place_and_sets_only_hit_nt(name: str) -> None:
    source = ScriptedSource(hit=lambda c: min(c) < 30)
    arm = body(source)
    t = arm.terminals()
    assert t[name]() is False
    assert tuple(arm.config) == START
    assert (t["HitPT"](), t["HitNT"]()) == (False, True)
    assert t["Ep"]() is True
    assert (t["HitPT"](), t["HitNT"]()) == (False, True)
    assert t["Em"]() is True
    assert (t["HitPT"](), t["HitNT"]()) == (False, False)


def test_a_hit_keeps_the_last_observation() -> None:
    source = ScriptedSource(hit=lambda c: c[0] > 30, see=lambda c: c == START,
                            distance=lambda c: 50.0 + c[0])
    arm = body(source)
    t = arm.terminals()
    assert t["Sp"]() is False
    assert t["See"]() is True
    assert arm.distance == 80.0


def test_closer_and_farther_report_the_last_move() -> None:
    source = ScriptedSource(distance=lambda c: 100.0 - c[0],
                            hit=lambda c: c[2] > 30)
    arm = body(source)
    t = arm.terminals()
    assert (t["Closer"](), t["Farther"]()) == (False, False)   # before any move
    t["Sp"]()
    assert (t["Closer"](), t["Farther"]()) == (True, False)
    t["Sm"]()
    assert (t["Closer"](), t["Farther"]()) == (False, True)
    t["Ep"]()                                                   # same distance
    assert (t["Closer"](), t["Farther"]()) == (False, False)
    t["Sp"]()
    t["Wp"]()                                                   # a hit
    assert (t["Closer"](), t["Farther"]()) == (False, False)


def test_see_reports_the_line_of_sight_where_the_arm_is() -> None:
    source = ScriptedSource(see=lambda c: c[1] == 31)
    arm = body(source)
    t = arm.terminals()
    assert t["See"]() is False
    t["Ep"]()
    assert t["See"]() is True
    t["Ep"]()
    assert t["See"]() is False


@pytest.mark.parametrize(("distance", "on_target"), [
    (2.5, True), (2.999, True), (ON_TARGET_PX, False), (3.5, False), (80.0, False)])
def test_on_target_means_closer_than_three_pixels(distance: float, on_target: bool) -> None:
    arm = body(ScriptedSource(distance=lambda c: distance))
    assert arm.terminals()["OnTarget"]() is on_target


def test_on_target_follows_the_arm() -> None:
    source = ScriptedSource(distance=lambda c: 2.5 + abs(c[0] - 31))
    arm = body(source)
    t = arm.terminals()
    assert t["OnTarget"]() is False
    t["Sp"]()
    assert t["OnTarget"]() is True


# --- success and fitness -----------------------------------------------------------------------


def test_reaching_two_pixels_ends_the_run_with_fitness_1000() -> None:
    source = ScriptedSource(distance=lambda c: SUCCESS_PX + max(0, 35 - c[0]))
    result = run("Sp", source, budget=100)
    assert result.solved
    assert result.fitness == 1000.0
    assert result.moves == 5
    assert result.final == (35, 30, 30)
    assert source.commands() == ["Sp"] * 5


def test_success_ends_the_run_in_the_middle_of_a_pass() -> None:
    source = ScriptedSource(distance=lambda c: 1.0 if c[0] == 31 else 10.0)
    result = run("(IF Sp Sp Wm)", source, budget=100)
    assert source.commands() == ["Sp"]
    assert (result.moves, result.solved, result.fitness) == (1, True, 1000.0)


def test_a_start_on_the_target_needs_no_move() -> None:
    source = ScriptedSource(distance=lambda c: 1.5)
    result = run("Sp", source, budget=100)
    assert (result.moves, result.solved, result.fitness) == (0, True, 1000.0)
    assert source.commands() == []


def test_just_outside_two_pixels_is_not_success() -> None:
    source = ScriptedSource(distance=lambda c: SUCCESS_PX + 0.01 + max(0, 35 - c[0]))
    result = run("Sp", source, budget=20)
    assert not result.solved
    assert result.moves == 20
    assert result.distance == pytest.approx(SUCCESS_PX + 0.01)
    assert result.fitness == pytest.approx(1000.0 - SUCCESS_PX - 0.01)


@pytest.mark.parametrize("distance", [0.0, 1.0, SUCCESS_PX])
def test_fitness_is_1000_within_two_pixels(distance: float) -> None:
    assert fitness_of(distance) == 1000.0


@pytest.mark.parametrize("distance", [SUCCESS_PX + 1e-9, 2.5, 17.25, 300.0, 1500.0])
def test_fitness_is_1000_minus_the_distance_otherwise(distance: float) -> None:
    assert fitness_of(distance) == 1000.0 - distance


def test_the_evaluation_reports_the_final_distance_and_fitness() -> None:
    source = ScriptedSource(distance=lambda c: 10.0 * abs(c[0] - 40) + c[1])
    result = run("Sp", source, budget=3)
    assert result.distance == source.distance((33, 30, 30))
    assert result.fitness == fitness_of(result.distance)


def test_the_trace_lists_the_configurations_moved_to() -> None:
    source = ScriptedSource(hit=lambda c: c[2] > 30)
    trace: list[Config] = []
    evaluate(Program.from_text("(IF Wp Wp Sp)"), source, START, 4, trace=trace)
    assert trace == [(31, 30, 30), (32, 30, 30)]


# --- the real geometry -------------------------------------------------------------------------

WORLD_TEXT = """\
format 1
image 320 240
base 160 228
target 100 80 5
start 30 30 30
steps 50
obstacle 166 40 220 150   # right of the upright arm: one clockwise shoulder step hits it
"""


@pytest.fixture(scope="module")
def geometry() -> ArmGeometry:
    return ArmGeometry(parse_world(WORLD_TEXT, name="wall"))


def test_the_obstacle_world_is_as_the_tests_assume(geometry: ArmGeometry) -> None:
    assert geometry.world.start == START
    assert not geometry.observe(START).hit
    assert geometry.observe((31, 30, 30)).hit
    assert not geometry.observe((29, 30, 30)).hit


def test_moving_into_the_obstacle_fails_and_uses_the_budget(geometry: ArmGeometry) -> None:
    result = evaluate(Program.from_text("Sp"), GeometrySource(geometry), START, 6)
    assert result.moves == 6
    assert result.final == START
    assert result.distance == geometry.observe(START).distance
    assert result.fitness == 1000.0 - result.distance


def test_a_hit_on_the_geometry_sets_hit_pt(geometry: ArmGeometry) -> None:
    arm = ArmBody(GeometrySource(geometry), START, 10)
    t = arm.terminals()
    assert t["Sp"]() is False
    assert (t["HitPT"](), t["HitNT"]()) == (True, False)
    assert t["Sm"]() is True
    assert (t["HitPT"](), t["HitNT"]()) == (True, False)
    assert tuple(arm.config) == (29, 30, 30)


def test_moving_away_from_the_obstacle_follows_the_geometry(geometry: ArmGeometry) -> None:
    result = evaluate(Program.from_text("Sm"), GeometrySource(geometry), START, 5)
    assert result.final == (25, 30, 30)
    assert result.distance == geometry.observe((25, 30, 30)).distance
    assert result.fitness == fitness_of(result.distance)


def test_reaching_a_target_on_the_geometry_scores_1000(geometry: ArmGeometry) -> None:
    goal = (27, 30, 30)
    gx, gy = geometry.points(goal)[-1]
    text = WORLD_TEXT.replace("target 100 80 5", f"target {gx!r} {gy!r} 5")
    world_geometry = ArmGeometry(parse_world(text))
    result = evaluate(Program.from_text("(IF HitNT Ep Sm)"), GeometrySource(world_geometry),
                      START, 50)
    assert result.solved
    assert (result.fitness, result.moves, result.final) == (1000.0, 3, goal)


def reference_evaluate(tokens: tuple[str, ...], geometry: ArmGeometry, start: Config,
                       budget: int) -> tuple[float, int, Config]:
    """Tables 1 and 2 read literally: a recursive walk over the tree, one node at a time."""
    state: dict[str, Any] = {"config": list(start), "distance": geometry.observe(start).distance,
                             "see": geometry.observe(start).see, "steps": 0, "closer": False,
                             "farther": False, "HitPT": False, "HitNT": False}

    class Stop(Exception):
        pass

    def motor(joint: int, delta: int) -> bool:
        if state["steps"] >= budget or state["distance"] <= 2.0:
            raise Stop
        state["steps"] += 1
        target = list(state["config"])
        target[joint] += delta
        flag = "HitPT" if delta > 0 else "HitNT"
        obs = geometry.observe(target) if 0 <= target[joint] <= 59 else None
        state[flag] = obs is not None and obs.hit
        if obs is None or obs.hit:
            state["closer"] = state["farther"] = False
            return False
        state["closer"] = obs.distance < state["distance"]
        state["farther"] = obs.distance > state["distance"]
        state.update(config=target, distance=obs.distance, see=obs.see)
        return True

    sensors: dict[str, Callable[[], bool]] = {
        "Closer": lambda: state["closer"], "Farther": lambda: state["farther"],
        "HitPT": lambda: state["HitPT"], "HitNT": lambda: state["HitNT"],
        "OnTarget": lambda: state["distance"] < 3.0, "See": lambda: state["see"]}

    def tree(at: int) -> tuple[Any, int]:
        name = tokens[at]
        at += 1
        children = []
        for _ in range(REACHING.arity(name)):
            child, at = tree(at)
            children.append(child)
        return (name, *children), at

    def run_node(node: Any) -> bool:
        name, *kids = node
        if name in MOTOR_NAMES.values():
            joint, delta = next(k for k, v in MOTOR_NAMES.items() if v == name)
            return motor(joint, delta)
        if name in sensors:
            return sensors[name]()
        if name == "IF":
            return run_node(kids[1]) if run_node(kids[0]) else run_node(kids[2])
        if name == "IF-NOT":
            return run_node(kids[2]) if run_node(kids[0]) else run_node(kids[1])
        if name == "IF-AND":
            both = run_node(kids[0]) and run_node(kids[1])
            return run_node(kids[2]) if both else run_node(kids[3])
        either = run_node(kids[0]) or run_node(kids[1])
        return run_node(kids[2]) if either else run_node(kids[3])

    root, _ = tree(0)
    try:
        while state["distance"] > 2.0:
            before = state["steps"]
            run_node(root)
            if state["steps"] == before:
                break
    except Stop:
        pass
    config = state["config"]
    return fitness_of(state["distance"]), state["steps"], (config[0], config[1], config[2])


def grow(rng: np.random.Generator, max_depth: int) -> list[str]:
    if max_depth == 1 or rng.random() < 0.3:
        return [str(rng.choice(REACHING.terminals))]
    name = str(rng.choice(list(REACHING.functions)))
    tokens = [name]
    for _ in range(REACHING.arity(name)):
        tokens += grow(rng, max_depth - 1)
    return tokens


def swap_if_not(tokens: tuple[str, ...]) -> tuple[str, ...]:
    """Every (IF-NOT c a b) rewritten as (IF c b a)."""
    program = Program.from_tokens(tokens)
    if tokens[0] not in REACHING.functions:
        return tokens
    children, at = [], 1
    while at < len(tokens):
        end = program.subtree_end(at)
        children.append(swap_if_not(tokens[at:end]))
        at = end
    if tokens[0] == "IF-NOT":
        return ("IF", *children[0], *children[2], *children[1])
    return (tokens[0], *(t for child in children for t in child))


@pytest.mark.parametrize("seed", range(3))
def test_random_programs_behave_as_tables_1_and_2_say(geometry: ArmGeometry, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(60):
        tokens = tuple(grow(rng, 5))
        start = (int(rng.integers(0, 60)), int(rng.integers(0, 60)), int(rng.integers(0, 60)))
        if geometry.observe(start).hit:
            continue
        got = evaluate(Program.from_tokens(tokens), GeometrySource(geometry), start, 40)
        expected = reference_evaluate(tokens, geometry, start, 40)
        assert (got.fitness, got.moves, got.final) == expected, Program.from_tokens(tokens)


@pytest.mark.parametrize("seed", range(2))
def test_if_not_is_if_with_its_branches_swapped(geometry: ArmGeometry, seed: int) -> None:
    rng = np.random.default_rng(50 + seed)
    checked = 0
    while checked < 40:
        tokens = tuple(grow(rng, 5))
        if "IF-NOT" not in tokens:
            continue
        checked += 1
        plain = evaluate(Program.from_tokens(tokens), GeometrySource(geometry), START, 40)
        swapped = evaluate(Program.from_tokens(swap_if_not(tokens)), GeometrySource(geometry),
                           START, 40)
        assert plain == swapped
