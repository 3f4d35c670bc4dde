"""Configuration-space analysis of a reaching world: free set, shortest paths, greedy descent.

The arm has ``60**3`` configurations, indexed as in :func:`config_index`. Two configurations are
neighbours when they differ by one step of one joint: the six motor commands. The analysis
proves an environment's properties (solvable, how far the nearest solution is, whether plain
distance descent gets stuck) without running any program.

Collisions come from :class:`ArmGeometry` (pymunk queries), evaluated per link: the upper arm
depends only on the shoulder, the forearm on shoulder and elbow, so each is queried once for all
configurations sharing it, and a link whose bounding box is clear of every obstacle is not
queried at all.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from ._arm import LINK_RADIUS, ArmGeometry, Config, config_index, index_config
from ._world import POSITIONS_PER_JOINT, STEP_DEGREES

__all__ = [
    "SOLUTION_PX",
    "CSpaceReport",
    "analyse_cspace",
    "effector_distances",
    "free_configurations",
    "greedy_rollout",
    "joint_marks",
    "neighbours",
    "reachable_configurations",
    "shortest_free_path",
    "solutions",
]

N = POSITIONS_PER_JOINT
SIZE = N ** 3
SOLUTION_PX = 2.0
"""A configuration solves the task when its end effector is this close to the target, px."""
# Flat-index offset and joint of each motor command, in the order Sp Sm Ep Em Wp Wm.
_MOVES = ((0, N * N, 1), (0, -N * N, -1), (1, N, 1), (1, -N, -1), (2, 1, 1), (2, -1, -1))
# Bounding boxes are widened by this much beyond the link radius so rounding cannot skip a hit.
_BOX_MARGIN = 1e-6

Goal = np.ndarray | Iterable[int] | Callable[[Config], bool]


def joint_marks(geometry: ArmGeometry) -> np.ndarray:
    """Mark positions of every configuration, shape (60, 60, 60, 4, 2), px.

    Computed with the same floating-point operations, in the same order, as
    :meth:`ArmGeometry.points`, so every value equals the one a single observation gives.
    """
    steps = [math.radians(-STEP_DEGREES * (p - 30)) for p in range(N)]
    a0 = np.array([math.radians(180.0 - STEP_DEGREES * p) for p in range(N)])
    a1 = a0[:, None] + np.array(steps)[None, :]
    a2 = a1[:, :, None] + np.array(steps)[None, None, :]
    (bx, by), (l0, l1, l2) = geometry.world.base, geometry.world.links
    marks = np.empty((N, N, N, 4, 2))
    marks[..., 0, 0], marks[..., 0, 1] = bx, by
    x1, y1 = bx + l0 * _cos(a0), by - l0 * _sin(a0)
    x2, y2 = x1[:, None] + l1 * _cos(a1), y1[:, None] - l1 * _sin(a1)
    x3, y3 = x2[:, :, None] + l2 * _cos(a2), y2[:, :, None] - l2 * _sin(a2)
    marks[..., 1, 0], marks[..., 1, 1] = x1[:, None, None], y1[:, None, None]
    marks[..., 2, 0], marks[..., 2, 1] = x2[:, :, None], y2[:, :, None]
    marks[..., 3, 0], marks[..., 3, 1] = x3, y3
    return marks


def _cos(angles: np.ndarray) -> np.ndarray:
    # math.cos, not np.cos: numpy's vectorised cosine may differ in the last bit.
    return np.array([math.cos(a) for a in angles.ravel()]).reshape(angles.shape)


def _sin(angles: np.ndarray) -> np.ndarray:
    return np.array([math.sin(a) for a in angles.ravel()]).reshape(angles.shape)


def free_configurations(geometry: ArmGeometry, marks: np.ndarray | None = None) -> np.ndarray:
    """Boolean array over all ``60**3`` configurations: True where the arm does not hit.

    Equal to ``not geometry.observe(index_config(i)).hit`` for every ``i``. A geometry with
    its collision grid answers from the grid (:meth:`ArmGeometry.free_mask`); one without
    (``use_grid=False``, the reference the grid is checked against) queries pymunk for every
    link that comes near an obstacle, through the exact ``marks``.
    """
    if geometry.use_grid:
        return geometry.free_mask()
    marks = joint_marks(geometry) if marks is None else marks
    w, h = geometry.world.width, geometry.world.height
    xs, ys = marks[..., 0], marks[..., 1]
    free = np.all((xs >= 0.0) & (xs < w) & (ys >= 0.0) & (ys < h), axis=-1)
    if geometry.world.obstacles:
        upper = _link_free(geometry, marks[:, 0, 0, 0], marks[:, 0, 0, 1])
        fore = _link_free(geometry, marks[:, :, 0, 1], marks[:, :, 0, 2])
        free &= upper[:, None, None] & fore[:, :, None]
        free &= _link_free(geometry, marks[..., 2, :], marks[..., 3, :], only=free)
    return free.ravel()


def _link_free(geometry: ArmGeometry, a: np.ndarray, b: np.ndarray,
               only: np.ndarray | None = None) -> np.ndarray:
    """Per link ``a[k] -> b[k]`` (arrays of points, last axis x y): True where it hits nothing."""
    shape = a.shape[:-1]
    a2, b2 = a.reshape(-1, 2), b.reshape(-1, 2)
    near = _near_obstacle(geometry, a2, b2)
    if only is not None:
        near &= only.ravel()
    free = np.ones(len(a2), dtype=bool)
    for k in np.flatnonzero(near):
        free[k] = not geometry.segment_hits((a2[k, 0], a2[k, 1]), (b2[k, 0], b2[k, 1]))
    return free.reshape(shape)


def _near_obstacle(geometry: ArmGeometry, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """True where the link's widened bounding box overlaps some obstacle's: worth a query."""
    pad = LINK_RADIUS + _BOX_MARGIN
    lo, hi = np.minimum(a, b) - pad, np.maximum(a, b) + pad
    near = np.zeros(len(a), dtype=bool)
    for r in geometry.world.obstacles:
        near |= (lo[:, 0] <= r.x1) & (hi[:, 0] >= r.x0) & (lo[:, 1] <= r.y1) & (hi[:, 1] >= r.y0)
    return near


def effector_distances(geometry: ArmGeometry, marks: np.ndarray | None = None) -> np.ndarray:
    """End effector to target distance of every configuration, shape (216000,), px."""
    marks = joint_marks(geometry) if marks is None else marks
    tx, ty = geometry.world.target
    return np.hypot(marks[..., 3, 0] - tx, marks[..., 3, 1] - ty).ravel()


def solutions(geometry: ArmGeometry, free: np.ndarray | None = None,
              within: float = SOLUTION_PX) -> np.ndarray:
    """Flat indices of the free configurations whose end effector is ``within`` px of the target."""
    free = free_configurations(geometry) if free is None else free
    return np.flatnonzero(free & (effector_distances(geometry) <= within))


def neighbours(config: Config) -> list[Config]:
    """The configurations one motor command away (Sp Sm Ep Em Wp Wm order), inside joint range."""
    result: list[Config] = []
    for joint, _, delta in _MOVES:
        moved = list(config)
        moved[joint] += delta
        if 0 <= moved[joint] < N:
            result.append((moved[0], moved[1], moved[2]))
    return result


def shortest_free_path(geometry: ArmGeometry, start: Config, goal: Goal,
                       free: np.ndarray | None = None) -> list[Config] | None:
    """Fewest single-step moves from ``start`` to a goal configuration, through free ones only.

    ``goal`` is a boolean mask over all configurations, flat indices, or a predicate on a
    configuration. The path starts with ``start`` and ends at a goal; ``None`` when no goal is
    reachable (or ``start`` itself hits).
    """
    free = free_configurations(geometry) if free is None else free
    goals = _goal_mask(goal)
    origin = config_index(start)
    if not free[origin]:
        return None
    parent = np.full(SIZE, -1, dtype=np.int64)
    parent[origin] = origin
    frontier = np.array([origin], dtype=np.int64)
    while frontier.size and not goals[frontier].any():
        frontier = _expand(frontier, free, parent)
    reached = frontier[goals[frontier]] if frontier.size else frontier
    if not reached.size:
        return None
    return _walk_back(int(reached[0]), parent)


def reachable_configurations(geometry: ArmGeometry, start: Config,
                             free: np.ndarray | None = None) -> np.ndarray:
    """Boolean array over all configurations: True where free single-step moves lead from start."""
    free = free_configurations(geometry) if free is None else free
    parent = np.full(SIZE, -1, dtype=np.int64)
    origin = config_index(start)
    if not free[origin]:
        return parent >= 0
    parent[origin] = origin
    frontier = np.array([origin], dtype=np.int64)
    while frontier.size:
        frontier = _expand(frontier, free, parent)
    return parent >= 0


def _goal_mask(goal: Goal) -> np.ndarray:
    if callable(goal):
        return np.fromiter((goal(index_config(i)) for i in range(SIZE)), dtype=bool, count=SIZE)
    array = np.asarray(goal if isinstance(goal, np.ndarray) else list(goal))
    if array.dtype == bool:
        if array.shape != (SIZE,):
            raise ValueError(f"a goal mask has shape ({SIZE},), got {array.shape}")
        return array
    mask = np.zeros(SIZE, dtype=bool)
    mask[array.astype(np.int64)] = True
    return mask


def _expand(frontier: np.ndarray, free: np.ndarray, parent: np.ndarray) -> np.ndarray:
    """One BFS level: unvisited free neighbours of ``frontier``, their parents recorded."""
    fresh: list[np.ndarray] = []
    for joint, offset, delta in _MOVES:
        position = (frontier // (N ** (2 - joint))) % N
        source = frontier[(position + delta >= 0) & (position + delta < N)]
        target = source + offset
        keep = free[target] & (parent[target] < 0)
        source, target = source[keep], target[keep]
        parent[target] = source
        fresh.append(target)
    return np.unique(np.concatenate(fresh))


def _walk_back(index: int, parent: np.ndarray) -> list[Config]:
    path = [index]
    while parent[path[-1]] != path[-1]:
        path.append(int(parent[path[-1]]))
    return [index_config(i) for i in reversed(path)]


def greedy_rollout(geometry: ArmGeometry, start: Config, budget: int,
                   within: float = SOLUTION_PX) -> tuple[float, list[Config]]:
    """The greedy policy: each step, the non-hitting move that most reduces the distance.

    Stops at a local minimum (no move reduces the distance), within ``within`` px of the
    target, or after ``budget`` moves. Returns the final distance and the visited path
    (``start`` first).
    """
    obs = geometry.observe(start)
    path = [obs.config]
    distance = obs.distance
    while len(path) <= budget and distance > within:
        best = min((geometry.observe(c) for c in neighbours(path[-1])),
                   key=lambda o: (o.hit, o.distance))
        if best.hit or best.distance >= distance:
            break
        path.append(best.config)
        distance = best.distance
    return distance, path


@dataclass(frozen=True)
class CSpaceReport:
    """Measured properties of one world."""

    world: str
    """Environment name."""
    free_fraction: float
    """Share of the 60**3 configurations that do not hit, 0..1."""
    solution_count: int
    """Free configurations within SOLUTION_PX of the target."""
    start_distance: float
    """End effector to target at the start configuration, px."""
    shortest_path: int | None
    """Fewest moves from the start to a solution through free configurations (None: none)."""
    greedy_distance: float
    """Final distance of the greedy policy from the start within the step budget, px."""
    greedy_moves: int
    """Moves the greedy policy made before it stopped."""
    steps: int
    """The world's step budget, motor commands."""


def analyse_cspace(geometry: ArmGeometry, free: np.ndarray | None = None
                   ) -> tuple[CSpaceReport, list[Config] | None]:
    """All properties of ``geometry``'s world, plus one shortest path to a solution.

    ``free`` is the world's :func:`free_configurations`, when the caller has it already.
    """
    world = geometry.world
    marks = joint_marks(geometry)
    free = free_configurations(geometry, marks) if free is None else free
    goal = free & (effector_distances(geometry, marks) <= SOLUTION_PX)
    path = shortest_free_path(geometry, world.start, goal, free)
    greedy_distance, greedy_path = greedy_rollout(geometry, world.start, world.steps)
    report = CSpaceReport(
        world=world.name, free_fraction=float(free.mean()), solution_count=int(goal.sum()),
        start_distance=geometry.observe(world.start).distance,
        shortest_path=None if path is None else len(path) - 1,
        greedy_distance=greedy_distance, greedy_moves=len(greedy_path) - 1, steps=world.steps)
    return report, path
