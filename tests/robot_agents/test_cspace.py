"""Configuration-space analysis: it agrees with single observations, and its searches are right."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from robot_agents import (
    POSITIONS_PER_JOINT,
    SOLUTION_PX,
    ArmGeometry,
    Config,
    World,
    config_index,
    effector_distances,
    free_configurations,
    greedy_rollout,
    index_config,
    joint_marks,
    neighbours,
    parse_world,
    reachable_configurations,
    shortest_free_path,
    solutions,
)

SIZE = POSITIONS_PER_JOINT ** 3


def world(*obstacles: str, target: str = "235 120", image: str = "320 240") -> World:
    lines = ["format 1", f"image {image}", "base 160 228", f"target {target} 5",
             "start 30 30 30", "steps 150"]
    lines += [f"obstacle {rect}" for rect in obstacles]
    return parse_world("\n".join(lines) + "\n", name="test")


OPEN = world()
WALLS = world("200 150 215 240", "100 60 140 120", "150 20 300 35", image="300 230")


def sample(seed: int, count: int) -> list[int]:
    return [int(i) for i in np.random.default_rng(seed).integers(0, SIZE, size=count)]


def l1(a: Config, b: Config) -> int:
    return sum(abs(x - y) for x, y in zip(a, b, strict=True))


def assert_free_walk(path: list[Config], free: np.ndarray) -> None:
    for before, after in itertools.pairwise(path):
        assert after in neighbours(before)
    assert all(free[config_index(c)] for c in path)


@pytest.fixture(scope="module")
def walls() -> tuple[ArmGeometry, np.ndarray]:
    geometry = ArmGeometry(WALLS)
    return geometry, free_configurations(geometry)


def test_marks_equal_single_observations_exactly() -> None:
    geometry = ArmGeometry(WALLS)
    marks = joint_marks(geometry).reshape(SIZE, 4, 2)
    for index in sample(1, 500):
        assert tuple(map(tuple, marks[index])) == geometry.points(index_config(index))


def test_free_set_equals_single_observations(walls: tuple[ArmGeometry, np.ndarray]) -> None:
    _, free = walls
    assert 0.1 < free.mean() < 0.9
    fresh = ArmGeometry(WALLS)
    edges = np.flatnonzero(np.diff(free.astype(np.int8)))       # where free turns to hit
    checked = sample(2, 3000) + [int(i) for i in edges[::max(1, edges.size // 2000)]]
    for index in checked:
        assert free[index] == (not fresh.observe(index_config(index)).hit), index_config(index)


def test_distances_equal_single_observations() -> None:
    geometry = ArmGeometry(WALLS)
    distances = effector_distances(geometry)
    for index in sample(3, 300):
        assert distances[index] == pytest.approx(geometry.observe(index_config(index)).distance)


def test_solutions_are_exactly_the_free_configurations_near_the_target(
        walls: tuple[ArmGeometry, np.ndarray]) -> None:
    geometry, free = walls
    found = solutions(geometry, free)
    expected = np.flatnonzero(free & (effector_distances(geometry) <= SOLUTION_PX))
    assert found.size > 0
    assert np.array_equal(found, expected)
    for index in found:
        obs = geometry.observe(index_config(int(index)))
        assert not obs.hit and obs.distance <= SOLUTION_PX


def test_neighbours_stay_inside_the_joint_range() -> None:
    assert len(neighbours((30, 30, 30))) == 6
    assert sorted(neighbours((0, 0, 59))) == [(0, 0, 58), (0, 1, 59), (1, 0, 59)]


def test_shortest_path_without_obstacles_is_the_manhattan_distance() -> None:
    geometry = ArmGeometry(world(image="4096 4096"))
    free = np.ones(SIZE, dtype=bool)
    goal = (36, 21, 40)
    for form in ([config_index(goal)], lambda c: c == goal):
        path = shortest_free_path(geometry, (30, 30, 30), form, free)
        assert path is not None
        assert path[0] == (30, 30, 30) and path[-1] == goal
        assert len(path) - 1 == l1((30, 30, 30), goal)
        assert_free_walk(path, free)


def test_shortest_path_detours_around_a_blocked_plane() -> None:
    geometry = ArmGeometry(OPEN)
    cube = np.ones((POSITIONS_PER_JOINT,) * 3, dtype=bool)
    cube[32] = False
    cube[32, 40] = True                                  # the only way through the plane
    free = cube.ravel()
    goal = np.zeros(SIZE, dtype=bool)
    goal[config_index((34, 30, 30))] = True
    path = shortest_free_path(geometry, (30, 30, 30), goal, free)
    assert path is not None
    assert len(path) - 1 == 4 + 2 * 10                   # four shoulder steps, elbow out and back
    assert (32, 40, 30) in path
    assert_free_walk(path, free)
    reach = reachable_configurations(geometry, (30, 30, 30), free)
    assert np.array_equal(reach, free)
    assert reach[config_index((34, 30, 30))]


def test_no_path_when_the_goal_is_cut_off_or_the_start_hits() -> None:
    geometry = ArmGeometry(OPEN)
    cube = np.ones((POSITIONS_PER_JOINT,) * 3, dtype=bool)
    cube[32] = False
    free = cube.ravel()
    assert shortest_free_path(geometry, (30, 30, 30), [config_index((34, 30, 30))], free) is None
    reach = reachable_configurations(geometry, (30, 30, 30), free)
    assert reach[config_index((31, 59, 0))] and not reach[config_index((33, 0, 0))]
    free[config_index((30, 30, 30))] = False
    assert shortest_free_path(geometry, (30, 30, 30), [config_index((29, 30, 30))], free) is None
    assert not reachable_configurations(geometry, (30, 30, 30), free).any()


def test_a_goal_mask_of_the_wrong_shape_is_refused() -> None:
    with pytest.raises(ValueError, match="goal mask"):
        shortest_free_path(ArmGeometry(OPEN), (30, 30, 30), np.zeros(10, dtype=bool))


def test_shortest_path_through_real_obstacles_avoids_them(
        walls: tuple[ArmGeometry, np.ndarray]) -> None:
    geometry, free = walls
    goal = solutions(geometry, free)
    path = shortest_free_path(geometry, (30, 30, 30), goal, free)
    assert path is not None
    assert_free_walk(path, free)
    assert geometry.observe(path[-1]).distance <= SOLUTION_PX
    assert not any(geometry.observe(c).hit for c in path)


def test_greedy_descends_until_a_local_minimum(walls: tuple[ArmGeometry, np.ndarray]) -> None:
    geometry, free = walls
    starts = [c for c in [(30, 30, 30), (10, 45, 20), (50, 20, 30), (20, 10, 50)]
              if free[config_index(c)]]
    assert len(starts) >= 3
    for start in starts:
        distance, path = greedy_rollout(geometry, start, budget=500)
        assert path[0] == start
        assert_free_walk(path, free)
        distances = [geometry.observe(c).distance for c in path]
        assert all(b < a for a, b in itertools.pairwise(distances))
        assert distance == distances[-1]
        if distance > SOLUTION_PX:
            for other in neighbours(path[-1]):
                obs = geometry.observe(other)
                assert obs.hit or obs.distance >= distance


def test_greedy_respects_its_budget() -> None:
    geometry = ArmGeometry(OPEN)
    full_distance, full = greedy_rollout(geometry, (30, 30, 30), budget=1000)
    assert len(full) - 1 > 5
    distance, path = greedy_rollout(geometry, (30, 30, 30), budget=5)
    assert len(path) - 1 == 5
    assert path == full[:6]
    assert distance > full_distance
