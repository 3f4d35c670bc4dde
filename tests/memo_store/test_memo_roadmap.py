"""The memo as a roadmap: straight segments through known-free configurations only."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from memo_store import NoPathError, Roadmap, segment_cells
from robot_agents import ArmGeometry, parse_world

WALL = """format 1
image 320 240
base 160 228
target 250 60 5
start 30 30 30
obstacle 150 40 172 85
"""
"""A block above the shoulder: the arm stretched out cannot swing from one side to the other,
bent it passes underneath."""
WRIST = range(26, 35)
"""Wrist positions of the slab of configurations the tests know."""


def _dense(a: tuple[int, ...], b: tuple[int, ...]) -> set[tuple[int, ...]]:
    """Cells of a segment by fine sampling, off every cell border (a sample exactly on a
    border would pick a side)."""
    t = ((np.arange(4000) + 0.3137) / 4000)[:, None]
    points = np.floor(np.array(a) + t * (np.array(b) - np.array(a)) + 0.5).astype(int)
    return {a, b} | {tuple(int(v) for v in p) for p in points}


@pytest.mark.parametrize("seed", range(5))
def test_segment_cells_cover_the_line_and_join_up(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(40):
        a = tuple(int(v) for v in rng.integers(0, 60, 3))
        b = tuple(int(v) for v in rng.integers(0, 60, 3))
        cells = segment_cells(a, b)
        assert cells[0] == a and cells[-1] == b and len(set(cells)) == len(cells)
        assert _dense(a, b) <= set(cells)
        for here, there in itertools.pairwise(cells):
            assert max(abs(x - y) for x, y in zip(here, there, strict=True)) == 1
        assert set(segment_cells(b, a)) == set(cells)


def test_a_diagonal_through_a_corner_passes_only_its_ends() -> None:
    assert segment_cells((0, 0, 0), (1, 1, 0)) == [(0, 0, 0), (1, 1, 0)]
    assert segment_cells((0, 0, 0), (2, 1, 0)) == [(0, 0, 0), (1, 0, 0), (1, 1, 0), (2, 1, 0)]
    assert segment_cells((5, 5, 5), (5, 5, 2)) == [(5, 5, 5), (5, 5, 4), (5, 5, 3), (5, 5, 2)]


@pytest.fixture(scope="module")
def wall() -> tuple[ArmGeometry, np.ndarray, np.ndarray]:
    """The world, the truth (colliding configurations) and what the memo knows is free:
    every configuration of the wrist slab, the colliding ones known as collisions."""
    geometry = ArmGeometry(parse_world(WALL, name="wall"))
    hit = np.zeros((60, 60, 60), dtype=bool)
    known_free = np.zeros((60, 60, 60), dtype=bool)
    for p0, p1, p2 in itertools.product(range(60), range(60), WRIST):
        hit[p0, p1, p2] = geometry.observe((p0, p1, p2)).hit
        known_free[p0, p1, p2] = not hit[p0, p1, p2]
    return geometry, hit, known_free


def test_sync_paths_go_around_the_obstacle_through_known_free_configurations(
        wall: tuple[ArmGeometry, np.ndarray, np.ndarray]) -> None:
    _, hit, known_free = wall
    roadmap = Roadmap(known_free)
    start, goal = (10, 30, 30), (50, 30, 30)  # stretched out, left and right of the post
    assert hit[tuple(zip(*segment_cells(start, goal), strict=True))].any()  # blind jump hits
    path = roadmap.plan(start, goal)
    assert path[-1] == goal and len(path) >= 2
    for a, b in itertools.pairwise([start, *path]):
        for cell in segment_cells(a, b):
            assert known_free[cell] and not hit[cell], (a, b, cell)
    rng = np.random.default_rng(3)
    free = np.argwhere(known_free)
    for _ in range(8):
        a, b = (tuple(int(v) for v in free[i]) for i in rng.integers(0, len(free), 2))
        waypoints = roadmap.plan(a, b)
        assert waypoints[-1:] == [b] or a == b
        for u, v in itertools.pairwise([a, *waypoints]):
            assert all(known_free[c] and not hit[c] for c in segment_cells(u, v))


def test_no_path_when_the_known_configurations_do_not_join() -> None:
    known = np.zeros((60, 60, 60), dtype=bool)
    known[5:15, 5:15, 5:15] = True
    known[40:50, 40:50, 40:50] = True
    with pytest.raises(NoPathError, match="no chain"):
        Roadmap(known).plan((10, 10, 10), (45, 45, 45))
    with pytest.raises(NoPathError, match="not known to be free"):
        Roadmap(known).plan((10, 10, 10), (30, 30, 30))


def test_a_clear_line_is_one_move() -> None:
    known = np.zeros((60, 60, 60), dtype=bool)
    for cell in segment_cells((0, 0, 0), (20, 10, 5)):
        known[cell] = True
    assert Roadmap(known).plan((0, 0, 0), (20, 10, 5)) == [(20, 10, 5)]
    assert Roadmap(known).plan((3, 3, 3), (3, 3, 3)) == []


def _check_entry(known_free: np.ndarray, hit: np.ndarray, start: tuple[int, ...],
                 goal: tuple[int, ...], path: list[tuple[int, ...]]) -> None:
    """Every segment passes known-free configurations only, but for the goal at its very end."""
    assert path[-1] == goal
    for index, (a, b) in enumerate(itertools.pairwise([start, *path])):
        cells = segment_cells(a, b)
        last = index == len(path) - 1
        for cell in cells[:-1] if last else cells:
            assert known_free[cell] and not hit[cell] and cell != goal, (a, b, cell)


def test_an_unknown_goal_is_entered_by_the_last_segment_only(
        wall: tuple[ArmGeometry, np.ndarray, np.ndarray]) -> None:
    _, hit, known_free = wall
    roadmap = Roadmap(known_free)
    start = (10, 30, 30)
    unknown = [(p0, p1, WRIST.stop) for p0, p1 in [(50, 30), (30, 20), (12, 31), (45, 40)]]
    for goal in unknown:
        assert not roadmap.is_free(goal)
        with pytest.raises(NoPathError, match="not known to be free"):
            roadmap.plan(start, goal)
        line = roadmap.plan(start, goal, enter=True)
        _check_entry(known_free, hit, start, goal, line)
        step = roadmap.plan(start, goal, enter=True, step_in=True)
        _check_entry(known_free, hit, start, goal, step)
        before = [start, *step][-2]
        assert sum(abs(x - y) for x, y in zip(before, goal, strict=True)) == 1
        assert len(line) <= len(step)


def test_an_unknown_goal_in_plain_view_is_one_move() -> None:
    known = np.zeros((60, 60, 60), dtype=bool)
    cells = segment_cells((0, 0, 0), (20, 10, 5))
    for cell in cells[:-1]:
        known[cell] = True
    assert Roadmap(known).plan((0, 0, 0), (20, 10, 5), enter=True) == [(20, 10, 5)]
    # one servo step in: along the known line to the goal's known neighbour, then the step
    step = Roadmap(known).plan((0, 0, 0), (20, 10, 5), enter=True, step_in=True)
    assert step[-1] == (20, 10, 5) and len(step) >= 2
    assert sum(abs(x - y) for x, y in zip(step[-2], (20, 10, 5), strict=True)) == 1


def test_the_goal_to_enter_is_never_passed_through() -> None:
    known = np.zeros((60, 60, 60), dtype=bool)
    for x in range(0, 30):
        known[x, 5, 5] = True
    known[10, 5, 5] = False  # the unknown goal sits on the only known corridor
    beyond = (20, 5, 5)
    with pytest.raises(NoPathError):
        Roadmap(known).plan((0, 5, 5), beyond)  # the corridor is cut at the goal
    assert Roadmap(known).plan((0, 5, 5), (10, 5, 5), enter=True) == [(10, 5, 5)]
    assert Roadmap(known).plan((25, 5, 5), (10, 5, 5), enter=True) == [(10, 5, 5)]
