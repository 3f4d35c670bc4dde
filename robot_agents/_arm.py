"""The 3-DOF planar arm of seed 000: kinematics, and collisions by pymunk geometry queries.

Joint ``i`` has servo positions ``0..59``, 3 degrees apart. Angles are measured on the
camera image (x to the right, y downwards) counterclockwise from the +x axis as a viewer sees
it. Increasing a servo position rotates its joint **clockwise** on the image (the ``p`` motor
commands of Table 1):

* shoulder absolute angle = 180 deg - 3 deg * p0   (p0 = 0 points left, 59 nearly right)
* elbow relative angle    = -3 deg * (p1 - 30)      (p1 = 30 is straight)
* wrist relative angle    = -3 deg * (p2 - 30)

The four joint marks are the shoulder pivot (the world's ``base``), the elbow, the wrist and the
end effector (the hand's tip). A configuration *hits* when a link, as a segment of radius
``LINK_RADIUS``, overlaps an obstacle, or a mark leaves the image.

pymunk answers each query exactly but costs tens of microseconds. A geometry that learns many
configurations (an interpreter filling in its move tables, :meth:`ArmGeometry.free_mask`)
reads the codes of the whole grid from the grid cache (:mod:`._gridcache`) or classifies it
with numpy (:mod:`._grid`, tens of milliseconds), and asks pymunk only about the few
configurations the classification leaves undecided. numpy and pymunk are imported only for
that: a simulated worker whose grid is in the cache needs neither.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

from ._gridcache import NO, UNDECIDED, YES, GridCodes, grid_codes, load_cached_codes
from ._world import POSITIONS_PER_JOINT, STEP_DEGREES, World

if TYPE_CHECKING:
    import numpy as np
    import pymunk

    from ._grid import CollisionGrid

__all__ = [
    "GRID_AFTER_MISSES",
    "LINK_RADIUS",
    "POSE_TOLERANCE_STEPS",
    "ArmGeometry",
    "ArmObservation",
    "Config",
    "config_index",
    "index_config",
    "seen_positions",
]

Config = tuple[int, int, int]
LINK_RADIUS = 2.0
"""Half the drawn thickness of a link, px: the margin kept from obstacles."""
POSE_TOLERANCE_STEPS = 2.0
"""How far the camera may see a joint from its commanded position, servo steps (3 degrees
each), and the arm still count as standing where commanded, once the fixed zero offsets seen
at the start configuration are taken out. What is left is normal: a jitter redrawn at every
move, half the backlash on the side the joint came from, and the vision's reading of the
angle. On the emulator at noise level 1 (``NoiseModel``) that is 0.25 to 0.35 step (s.d.) per
joint, at most 1.3 steps over 150 random moves (the wrist: its short hand makes its angle the
hardest to read); at level 2 twice as much."""
N = POSITIONS_PER_JOINT
# A segment's box is widened by this beyond its radius before it is compared with the
# obstacles' boxes, so that rounding cannot make the quick test skip a query that would hit.
_BOX_MARGIN = 1e-6
GRID_AFTER_MISSES = 128
"""New observations after which :meth:`ArmGeometry.observe` classifies the whole grid."""


def config_index(config: Sequence[int]) -> int:
    """Flat index of a configuration in ``0 .. 60**3 - 1``."""
    return (config[0] * N + config[1]) * N + config[2]


def index_config(index: int) -> Config:
    """Inverse of :func:`config_index`."""
    return (index // (N * N), (index // N) % N, index % N)


@dataclass(frozen=True, slots=True)
class ArmObservation:
    """What the camera sees of the arm at one configuration: the effect a memo stores."""

    config: Config
    """Servo positions the observation was taken at."""
    points: tuple[tuple[float, float], ...]
    """Image positions of the four marks (shoulder, elbow, wrist, end effector), px."""
    hit: bool
    """A link overlaps an obstacle or a mark is outside the image."""
    see: bool
    """The segment end effector -> target crosses no obstacle."""
    distance: float
    """End effector to target centre, px."""


class ArmGeometry:
    """Exact kinematics and pymunk collision queries for one world, cached per configuration.

    With ``use_grid`` (the default) the collision grid is loaded from the grid cache
    (:mod:`._gridcache`) at the first new observation, or else classified on first need: the
    first :meth:`learn_move`, :meth:`free_mask`, or the ``GRID_AFTER_MISSES``-th new
    observation. Without it every new observation asks pymunk (the reference the grid is
    measured against).
    """

    def __init__(self, world: World, *, use_grid: bool = True) -> None:
        self.world = world
        self.use_grid = use_grid
        self._boxes = [(r.x0, r.y0, r.x1, r.y1) for r in world.obstacles]
        self._cache: dict[int, ArmObservation] = {}
        self._wrists: dict[tuple[int, int], tuple[tuple[tuple[float, float], ...], float]] = {}
        self._moves: dict[tuple[int, int], list[ArmObservation | bool | None]] = {}
        self._grid: CollisionGrid | None = None
        # The grid's codes as bytes (empty until known): indexing bytes gives a plain int,
        # faster than numpy, and a worker that reads them from the cache never imports numpy.
        self._hit_codes = self._see_codes = b""
        self._misses = 0

    def points(self, config: Sequence[int]) -> tuple[tuple[float, float], ...]:
        """The four mark positions of ``config``, px."""
        marks, angle = self._up_to_wrist(config[0], config[1])
        angle += math.radians(-STEP_DEGREES * (config[2] - 30))
        x, y = marks[-1]
        length = self.world.links[2]
        return (*marks, (x + length * math.cos(angle), y - length * math.sin(angle)))

    def _up_to_wrist(self, shoulder: int, elbow: int
                     ) -> tuple[tuple[tuple[float, float], ...], float]:
        """Shoulder, elbow and wrist marks and the forearm's angle, rad: the 60 configurations
        that differ only in the wrist share them, so they are computed once (the same
        operations in the same order as for the hand, so every mark is bit for bit the same)."""
        known = self._wrists.get((shoulder, elbow))
        if known is not None:
            return known
        (bx, by), links = self.world.base, self.world.links
        angle = math.radians(180.0 - STEP_DEGREES * shoulder)
        x, y = bx + links[0] * math.cos(angle), by - links[0] * math.sin(angle)
        elbow_mark = (x, y)
        angle += math.radians(-STEP_DEGREES * (elbow - 30))
        x += links[1] * math.cos(angle)
        y -= links[1] * math.sin(angle)
        known = self._wrists[(shoulder, elbow)] = (((bx, by), elbow_mark, (x, y)), angle)
        return known

    def segment_hits(self, a: tuple[float, float], b: tuple[float, float],
                     radius: float = LINK_RADIUS) -> bool:
        """True when the segment ``a-b`` of ``radius`` overlaps an obstacle."""
        # pymunk reports only shapes whose boxes overlap the segment's box; test the boxes
        # here first, so the usual case (no obstacle near) costs no query.
        reach = radius + _BOX_MARGIN
        (ax, ay), (bx, by) = a, b
        left, right = (ax - reach, bx + reach) if ax <= bx else (bx - reach, ax + reach)
        top, bottom = (ay - reach, by + reach) if ay <= by else (by - reach, ay + reach)
        for x0, y0, x1, y1 in self._boxes:
            if x0 <= right and left <= x1 and y0 <= bottom and top <= y1:
                break
        else:
            return False
        import pymunk

        space, body = self._pymunk
        # A new segment per query: moving one with unsafe_set_endpoints leaves its normal
        # flipped (Chipmunk sets it with perp, its constructor with rperp), and such a probe
        # can overlap an obstacle's corner with its end and still report no contact.
        probe = pymunk.Segment(body, a, b, radius)
        probe.cache_bb()
        return bool(space.shape_query(probe))

    @cached_property
    def _pymunk(self) -> tuple[pymunk.Space, pymunk.Body]:
        """The obstacles as a pymunk space, and the body the query segments hang on.

        Made on the first exact query, and pymunk imported only then: a geometry whose grid
        decides every configuration never needs it.
        """
        import pymunk

        space = pymunk.Space()
        for rect in self.world.obstacles:
            corners = [(rect.x0, rect.y0), (rect.x1, rect.y0), (rect.x1, rect.y1),
                       (rect.x0, rect.y1)]
            space.add(pymunk.Poly(space.static_body, corners))
        # A shape holds only a weak reference to its body: the body is kept here, or its
        # memory is freed and later queries read a dangling transform.
        return space, pymunk.Body(body_type=pymunk.Body.KINEMATIC)

    def hits(self, marks: Sequence[tuple[float, float]]) -> bool:
        """Collision of an arm drawn through ``marks`` (obstacles or image border)."""
        w, h = self.world.width, self.world.height
        for x, y in marks:
            if not (0.0 <= x < w and 0.0 <= y < h):
                return True
        segment_hits = self.segment_hits
        return any(segment_hits(marks[i], marks[i + 1]) for i in range(len(marks) - 1))

    def sees(self, effector: tuple[float, float]) -> bool:
        """Line of sight from the end effector to the target centre."""
        return not self.segment_hits(effector, self.world.target, radius=0.0)

    def move_table(self, joint: int, delta: int) -> list[ArmObservation | bool | None]:
        """What one servo step of ``joint`` by ``delta`` (+1 or -1) meets, by the
        :func:`config_index` of the configuration it starts from.

        An entry is the observation after the step when the arm ends free, True when it hits
        there, False when the joint is at the end of its range, and None until
        :meth:`learn_move` has filled it in. An interpreter that keeps the index of its
        configuration makes a known step with one list read: no call, no index arithmetic,
        no range test. One list of 60**3 entries per motor command and geometry (1.7 MB each
        on 64-bit CPython), made on first use and shared by every reader.
        """
        table = self._moves.get((joint, delta))
        if table is None:
            table = self._moves[(joint, delta)] = [None] * N ** 3
        return table

    def learn_move(self, joint: int, delta: int, index: int) -> ArmObservation | bool:
        """Fill in (and return) the entry ``index`` of :meth:`move_table`."""
        if not self._hit_codes and self.use_grid:
            self._adopt(grid_codes(self.world, LINK_RADIUS))
        place = N ** (2 - joint)
        entry: ArmObservation | bool = False
        if index // place % N != (N - 1 if delta > 0 else 0):
            neighbour = index + delta * place
            obs = self._cache.get(neighbour)
            if obs is None:
                obs = self._observe_new(neighbour, index_config(neighbour))
            entry = True if obs.hit else obs
        self.move_table(joint, delta)[index] = entry
        return entry

    def observe(self, config: Sequence[int]) -> ArmObservation:
        """The ideal camera's observation at ``config`` (cached)."""
        # Every motor command of every evaluation comes here: config_index is inlined.
        key = (config[0] * N + config[1]) * N + config[2]
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        return self._observe_new(key, config)

    def _observe_new(self, key: int, config: Sequence[int]) -> ArmObservation:
        marks = self.points(config)
        tx, ty = self.world.target
        ex, ey = marks[-1]
        hit_code = see_code = UNDECIDED
        if not self._hit_codes and self.use_grid:
            self._misses += 1
            cached = load_cached_codes(self.world, LINK_RADIUS) if self._misses == 1 else None
            if cached is not None:
                self._adopt(cached)
            elif self._misses >= GRID_AFTER_MISSES:
                self._adopt(grid_codes(self.world, LINK_RADIUS))
        if self._hit_codes and 0 <= config[0] < N and 0 <= config[1] < N \
                and 0 <= config[2] < N:
            hit_code, see_code = self._hit_codes[key], self._see_codes[key]
        obs = ArmObservation(  # positional: a few hundred thousand are made per run
            (int(config[0]), int(config[1]), int(config[2])), marks,
            self.hits(marks) if hit_code == UNDECIDED else hit_code == YES,
            self.sees(marks[-1]) if see_code == UNDECIDED else see_code == YES,
            math.hypot(ex - tx, ey - ty))
        self._cache[key] = obs
        return obs

    @property
    def has_grid(self) -> bool:
        """The collision grid has been loaded or classified."""
        return bool(self._hit_codes)

    def collision_grid(self) -> CollisionGrid:
        """Hit and sight codes of every configuration as numpy arrays (from the grid cache,
        or classified once, on the first call)."""
        from ._grid import CollisionGrid

        if not self._hit_codes:
            self._adopt(grid_codes(self.world, LINK_RADIUS))
        if self._grid is None:
            # Read-only views of the bytes: one copy of the codes, which no reader can change.
            self._grid = CollisionGrid.of_codes((self._hit_codes, self._see_codes))
        return self._grid

    def _adopt(self, codes: GridCodes) -> None:
        self._hit_codes, self._see_codes = codes

    def all_effectors(self) -> np.ndarray:
        """End-effector positions of all 60**3 configurations, shape (216000, 2), px."""
        import numpy as np

        p = np.arange(N, dtype=np.float64)
        a0 = np.radians(180.0 - STEP_DEGREES * p)[:, None, None]
        a1 = a0 + np.radians(-STEP_DEGREES * (p - 30))[None, :, None]
        a2 = a1 + np.radians(-STEP_DEGREES * (p - 30))[None, None, :]
        (bx, by), (l0, l1, l2) = self.world.base, self.world.links
        x = bx + l0 * np.cos(a0) + l1 * np.cos(a1) + l2 * np.cos(a2)
        y = by - l0 * np.sin(a0) - l1 * np.sin(a1) - l2 * np.sin(a2)
        return np.stack([x.ravel(), y.ravel()], axis=1)

    def free_mask(self) -> np.ndarray:
        """Boolean array over all 60**3 configurations: True where the arm does not hit."""
        import numpy as np

        if not self.use_grid:
            return np.fromiter((not self.observe(index_config(i)).hit for i in range(N ** 3)),
                               dtype=bool, count=N ** 3)
        codes = self.collision_grid().hit
        free = codes == NO
        for index in np.flatnonzero(codes == UNDECIDED):
            free[index] = not self.observe(index_config(int(index))).hit
        return free


def seen_positions(points: Sequence[tuple[float, float]]) -> tuple[float, ...]:
    """The fractional servo positions whose nominal kinematics point the links as ``points``
    (the marks, shoulder to end effector, px, y down) do: where the camera sees the joints.
    Position 30 of every joint is the arm straight up; a position step turns a joint by
    ``STEP_DEGREES`` clockwise in the image."""
    positions = []
    previous = 90.0  # the upper arm at position 30 points up the image
    for (x0, y0), (x1, y1) in itertools.pairwise(points):
        angle = math.degrees(math.atan2(y0 - y1, x1 - x0))
        relative = (angle - previous + 180.0) % 360.0 - 180.0
        positions.append(POSITIONS_PER_JOINT // 2 - relative / STEP_DEGREES)
        previous = angle
    return tuple(positions)
