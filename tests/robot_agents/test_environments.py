"""The shipped environments A-E: each is solvable, and B-E defeat plain distance descent.

The properties are proved on the configuration space (every one of the 60**3 configurations),
so they hold for any program, not only for the ones a run happens to try.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np
import pytest

from robot_agents import (
    SOLUTION_PX,
    ArmGeometry,
    Config,
    CSpaceReport,
    MotorCommand,
    SimArm,
    World,
    analyse_cspace,
    config_index,
    effector_distances,
    free_configurations,
    greedy_rollout,
    load_world,
    neighbours,
    reachable_configurations,
)

NAMES = list("ABCDE")
WITH_OBSTACLES = list("BCDE")
MIN_THICKNESS = 10.0
"""Thinner than this and one 3-degree step of a long arm could pass through, px."""
MIN_SHORTEST_PATH = 40
MAX_STEPS = 400
TARGET_SNAP_PX = 0.5


@dataclass(frozen=True)
class Analysis:
    world: World
    geometry: ArmGeometry
    free: np.ndarray
    reachable: np.ndarray
    report: CSpaceReport
    path: list[Config] | None
    greedy_path: list[Config]


def analysis_of(world: World) -> Analysis:
    geometry = ArmGeometry(world)
    free = free_configurations(geometry)
    report, path = analyse_cspace(geometry, free)
    _, greedy_path = greedy_rollout(geometry, world.start, world.steps)
    return Analysis(world, geometry, free, reachable_configurations(geometry, world.start, free),
                    report, path, greedy_path)


@pytest.fixture(scope="module")
def envs() -> dict[str, Analysis]:
    return {name: analysis_of(load_world(name)) for name in NAMES}


def test_a_has_no_obstacle(envs: dict[str, Analysis]) -> None:
    assert envs["A"].world.obstacles == ()


@pytest.mark.parametrize("name", WITH_OBSTACLES)
def test_obstacles_are_thick_and_inside_the_image(envs: dict[str, Analysis], name: str) -> None:
    world = envs[name].world
    assert world.obstacles
    for rect in world.obstacles:
        assert min(rect.x1 - rect.x0, rect.y1 - rect.y0) >= MIN_THICKNESS
        assert rect.x0 < world.width and rect.x1 > 0 and rect.y0 < world.height and rect.y1 > 0


@pytest.mark.parametrize("name", NAMES)
def test_start_is_free(envs: dict[str, Analysis], name: str) -> None:
    env = envs[name]
    assert not env.geometry.observe(env.world.start).hit
    assert env.report.start_distance > SOLUTION_PX


@pytest.mark.parametrize("name", NAMES)
def test_solvable_by_free_single_steps(envs: dict[str, Analysis], name: str) -> None:
    env = envs[name]
    assert env.report.solution_count > 0
    path = env.path
    assert path is not None
    assert path[0] == env.world.start
    for before, after in itertools.pairwise(path):
        assert after in neighbours(before)
    assert all(env.free[config_index(c)] for c in path)
    assert env.geometry.observe(path[-1]).distance <= SOLUTION_PX


@pytest.mark.parametrize("name", NAMES)
def test_shortest_path_replays_on_the_simulated_arm(envs: dict[str, Analysis], name: str) -> None:
    env = envs[name]
    assert env.path is not None
    arm = SimArm(env.world)
    arm.reset()
    for before, after in itertools.pairwise(env.path):
        joint = next(j for j in range(3) if before[j] != after[j])
        obs = arm.apply(MotorCommand(joint, after[joint] - before[joint]))
        assert not obs.hit
    assert arm.config == env.path[-1]
    assert arm.sense().distance <= SOLUTION_PX


@pytest.mark.parametrize("name", NAMES)
def test_target_sits_on_a_reachable_effector_position(envs: dict[str, Analysis],
                                                      name: str) -> None:
    env = envs[name]
    distances = effector_distances(env.geometry)[env.reachable & env.free]
    assert distances.min() <= TARGET_SNAP_PX


@pytest.mark.parametrize("name", WITH_OBSTACLES)
def test_greedy_policy_gets_stuck(envs: dict[str, Analysis], name: str) -> None:
    env = envs[name]
    assert env.report.greedy_distance > SOLUTION_PX
    assert env.report.greedy_moves < env.world.steps       # stopped by a local minimum
    end = env.greedy_path[-1]
    for other in neighbours(end):
        obs = env.geometry.observe(other)
        assert obs.hit or obs.distance >= env.report.greedy_distance


@pytest.mark.parametrize("name", WITH_OBSTACLES)
def test_shortest_path_is_long(envs: dict[str, Analysis], name: str) -> None:
    shortest = envs[name].report.shortest_path
    assert shortest is not None
    assert shortest >= MIN_SHORTEST_PATH


@pytest.mark.parametrize("name", NAMES)
def test_step_budget_leaves_room_but_stays_moderate(envs: dict[str, Analysis], name: str) -> None:
    env = envs[name]
    shortest = env.report.shortest_path
    assert shortest is not None
    assert 2 * shortest <= env.world.steps <= MAX_STEPS


@pytest.mark.parametrize("name", WITH_OBSTACLES)
def test_every_obstacle_matters(envs: dict[str, Analysis], name: str) -> None:
    env = envs[name]

    def outcome(report: CSpaceReport) -> tuple[int | None, float, int]:
        return report.shortest_path, round(report.greedy_distance, 6), report.solution_count

    for index in range(len(env.world.obstacles)):
        fewer = env.world.obstacles[:index] + env.world.obstacles[index + 1:]
        report, _ = analyse_cspace(ArmGeometry(replace(env.world, obstacles=fewer)))
        assert report.free_fraction > env.report.free_fraction
        assert outcome(report) != outcome(env.report), f"obstacle {index} changes nothing"
