"""The collision grid: every decided code equals pymunk's answer, and it is built only on need."""

from __future__ import annotations

import numpy as np
import pytest

from robot_agents import (
    CACHE_ENV,
    GRID_AFTER_MISSES,
    LINK_RADIUS,
    POSITIONS_PER_JOINT,
    ArmGeometry,
    CollisionGrid,
    World,
    classify_grid,
    config_index,
    free_configurations,
    index_config,
    load_world,
    parse_world,
)

N = POSITIONS_PER_JOINT
SIZE = N ** 3
ENVS = ["A", "B", "C", "D", "E"]


def world(*obstacles: str, image: str = "320 240", base: str = "160 228",
          target: str = "50 50") -> World:
    lines = ["format 1", f"image {image}", f"base {base}", "links 70 55 40",
             f"target {target} 5", "start 30 30 30"]
    lines += [f"obstacle {rect}" for rect in obstacles]
    return parse_world("\n".join(lines) + "\n", name="crafted")


def exact(geometry: ArmGeometry, index: int) -> tuple[bool, bool]:
    """pymunk's hit and see of one configuration."""
    marks = geometry.points(index_config(index))
    return geometry.hits(marks), geometry.sees(marks[-1])


def boundary(codes: np.ndarray) -> np.ndarray:
    """Flat indices whose hit code differs from a neighbour's: the arm next to an obstacle."""
    cube = codes.reshape(N, N, N)
    edge = np.zeros(cube.shape, dtype=bool)
    for axis in range(3):
        differs = np.diff(cube, axis=axis) != 0
        low = [slice(None)] * 3
        high = [slice(None)] * 3
        low[axis], high[axis] = slice(0, -1), slice(1, None)
        edge[tuple(low)] |= differs
        edge[tuple(high)] |= differs
    return np.flatnonzero(edge)


def checked_indices(grid: CollisionGrid, seed: int, sample: int = 2500,
                    edges: int = 2000) -> np.ndarray:
    """A random sample, configurations next to obstacles, and every undecided one."""
    rng = np.random.default_rng(seed)
    near = boundary(grid.hit)
    near = rng.choice(near, min(edges, len(near)), replace=False)
    return np.unique(np.concatenate([rng.choice(SIZE, sample, replace=False), near,
                                     grid.undecided()]))


def assert_agrees(geometry: ArmGeometry, grid: CollisionGrid, indices: np.ndarray) -> int:
    """Every decided code among ``indices`` equals pymunk; returns how many were decided."""
    decided = 0
    for index in indices:
        hit, see = exact(geometry, int(index))
        for code, answer, what in ((grid.hit[index], hit, "hit"), (grid.see[index], see, "see")):
            if code != CollisionGrid.UNDECIDED:
                decided += 1
                assert (code == CollisionGrid.YES) == answer, (what, index_config(int(index)))
    return decided


@pytest.mark.parametrize("env", ENVS)
def test_decided_codes_equal_pymunk_in_every_environment(env: str) -> None:
    reference = ArmGeometry(load_world(env), use_grid=False)
    grid = classify_grid(reference.world, LINK_RADIUS)
    indices = checked_indices(grid, seed=ENVS.index(env))
    assert assert_agrees(reference, grid, indices) > 1.9 * len(indices)
    assert len(grid.undecided()) < 0.01 * SIZE


@pytest.mark.parametrize("env", ENVS)
def test_observations_with_the_grid_equal_those_without(env: str) -> None:
    fast = ArmGeometry(load_world(env))
    slow = ArmGeometry(fast.world, use_grid=False)
    grid = fast.collision_grid()
    for index in checked_indices(grid, seed=10 + ENVS.index(env), sample=1000, edges=500):
        config = index_config(int(index))
        assert fast.observe(config) == slow.observe(config)  # points and distance included
    assert not slow.has_grid


@pytest.mark.parametrize("env", ENVS)
def test_free_mask_equals_the_per_link_pymunk_answers(env: str) -> None:
    geometry = ArmGeometry(load_world(env))
    reference = ArmGeometry(geometry.world, use_grid=False)
    free = geometry.free_mask()
    assert free.dtype == bool and free.shape == (SIZE,)
    assert np.array_equal(free, free_configurations(reference))
    for index in np.random.default_rng(7).choice(SIZE, 300, replace=False):
        assert free[index] == (not reference.observe(index_config(int(index))).hit)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_worlds_agree_with_pymunk(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rects = []
    for _ in range(3):
        x0, y0 = rng.integers(20, 260), rng.integers(20, 200)
        rects.append(f"{x0} {y0} {x0 + rng.integers(2, 60)} {y0 + rng.integers(2, 40)}")
    target = f"{rng.uniform(40, 280):.1f} {rng.uniform(30, 200):.1f}"
    reference = ArmGeometry(world(*rects, target=target), use_grid=False)
    grid = classify_grid(reference.world, LINK_RADIUS)
    assert_agrees(reference, grid, checked_indices(grid, seed, sample=1500, edges=1500))


# --- boundaries the grid must leave to pymunk -------------------------------------------------

def test_a_link_exactly_touching_an_obstacle_edge_is_left_to_pymunk() -> None:
    # The straight-up arm runs along x = 160: an edge at 160 + LINK_RADIUS touches it exactly.
    touching = ArmGeometry(world(f"{160 + LINK_RADIUS} 100 200 120"))
    reference = ArmGeometry(touching.world, use_grid=False)
    index = config_index((30, 30, 30))
    assert touching.collision_grid().hit[index] == CollisionGrid.UNDECIDED
    assert touching.observe((30, 30, 30)) == reference.observe((30, 30, 30))
    assert_agrees(reference, touching.collision_grid(), touching.collision_grid().undecided())


@pytest.mark.parametrize(("base", "config", "hit"), [
    ("165 200", (0, 30, 30), False),   # straight left, the end effector on x = 0 (inside)
    ("160 165", (30, 30, 30), False),  # straight up, the end effector on y = 0 (inside)
    ("320 200", (30, 30, 30), True),   # the base on x = 320 = width (outside)
])
def test_a_mark_on_the_image_border_is_left_to_pymunk(base: str, config: tuple[int, int, int],
                                                      hit: bool) -> None:
    geometry = ArmGeometry(world(base=base))
    reference = ArmGeometry(geometry.world, use_grid=False)
    assert geometry.collision_grid().hit[config_index(config)] == CollisionGrid.UNDECIDED
    assert geometry.observe(config) == reference.observe(config)
    assert geometry.observe(config).hit is hit


def test_a_sight_line_through_an_obstacle_corner_is_left_to_pymunk() -> None:
    # The straight-up arm's end effector is at (160, 63); the target at (200, 23) puts the
    # line of sight exactly through the corner (180, 43).
    geometry = ArmGeometry(world("180 43 200 50", target="200 23"))
    reference = ArmGeometry(geometry.world, use_grid=False)
    index = config_index((30, 30, 30))
    assert geometry.collision_grid().see[index] == CollisionGrid.UNDECIDED
    assert geometry.observe((30, 30, 30)) == reference.observe((30, 30, 30))


def test_a_link_end_that_overlaps_an_obstacle_corner_hits() -> None:
    # The hand's tip is 1.68 px from the wall's corner (239, 180), within LINK_RADIUS: the
    # link overlaps the wall. (A pymunk probe moved with unsafe_set_endpoints has its normal
    # flipped and reported no contact here.)
    geometry = ArmGeometry(load_world("B"))
    reference = ArmGeometry(geometry.world, use_grid=False)
    config = (33, 51, 58)
    wrist, tip = reference.points(config)[2:]
    assert reference.segment_hits(wrist, tip)
    assert geometry.collision_grid().hit[config_index(config)] == CollisionGrid.YES
    assert geometry.observe(config) == reference.observe(config)
    assert reference.observe(config).hit


# --- when the grid is built -------------------------------------------------------------------

@pytest.fixture
def no_grid_cache(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(CACHE_ENV, "")


def test_a_few_observations_do_not_build_the_grid(no_grid_cache: None) -> None:
    geometry = ArmGeometry(load_world("E"))
    for index in range(0, SIZE, SIZE // 20):
        geometry.observe(index_config(index))
    assert geometry.observe((30, 30, 30)).config == (30, 30, 30)
    assert not geometry.has_grid
    geometry.move_table(0, 1)
    assert not geometry.has_grid


def test_many_new_observations_build_the_grid(no_grid_cache: None) -> None:
    geometry = ArmGeometry(load_world("E"))
    for index in range(GRID_AFTER_MISSES - 1):
        geometry.observe(index_config(index))
    for _ in range(3):  # repeats are cache hits, not new observations
        geometry.observe(index_config(0))
    assert not geometry.has_grid
    geometry.observe(index_config(GRID_AFTER_MISSES))
    assert geometry.has_grid


def test_learning_a_move_builds_the_grid() -> None:
    geometry = ArmGeometry(load_world("D"))
    geometry.learn_move(2, 1, config_index((30, 30, 30)))
    assert geometry.has_grid


def test_without_the_grid_nothing_builds_it() -> None:
    geometry = ArmGeometry(load_world("D"), use_grid=False)
    geometry.learn_move(2, 1, config_index((30, 30, 30)))
    for index in range(2 * GRID_AFTER_MISSES):
        geometry.observe(index_config(index))
    assert not geometry.has_grid


def test_the_grid_is_small_and_read_only() -> None:
    grid = ArmGeometry(load_world("C")).collision_grid()
    for codes in (grid.hit, grid.see):
        assert codes.dtype == np.int8 and codes.shape == (SIZE,)
        assert set(np.unique(codes)) <= {CollisionGrid.NO, CollisionGrid.YES,
                                         CollisionGrid.UNDECIDED}
        with pytest.raises(ValueError):
            codes[0] = CollisionGrid.YES
