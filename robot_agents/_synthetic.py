"""A synthetic planar arm of any number of joints, for studies of how the memo scales.

It extends the 3-DOF arm of seed 000 (:mod:`robot_agents._arm`) to ``dof`` joints in the same
world: the same base, image, obstacles and target, the same total reach (by default ``dof``
equal links whose lengths add up to the world's three), 60 positions a joint, 3 degrees apart.
The first joint is the shoulder (absolute angle ``180 - 3 * p0`` degrees) and every later joint
turns relative to the one before (``-3 * (p - 30)`` degrees, 30 straight), as the elbow and
wrist of the real arm do. Collisions and line of sight are the 3-DOF arm's pymunk queries
(:meth:`ArmGeometry.hits`, :meth:`ArmGeometry.sees`) over ``dof + 1`` marks.

Its programs use Table 2 of seed 000 unchanged and Table 1 with one clockwise (``p``) and one
counterclockwise (``m``) motor terminal per joint: shoulder ``S``, elbows ``E`` (one elbow) or
``E1`` .. ``E<dof-2>``, wrist ``W`` (the last joint); with three joints that is exactly
:data:`schemas.REACHING`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from schemas import REACHING, PrimitiveSet

from ._arm import ArmGeometry, ArmObservation
from ._world import POSITIONS_PER_JOINT, STEP_DEGREES, World

__all__ = [
    "MAX_SYNTHETIC_DOF",
    "SENSING_TERMINALS",
    "SyntheticArm",
    "joint_names",
    "motor_terminals",
    "synthetic_primitives",
]

MAX_SYNTHETIC_DOF = 16
"""Most joints a synthetic arm may have."""
SENSING_TERMINALS = ("Closer", "Farther", "HitPT", "HitNT", "OnTarget", "See")
"""The sensing terminals of Table 1 (seed 000), the same for any number of joints."""
_STRAIGHT = POSITIONS_PER_JOINT // 2


def _check_dof(dof: int) -> None:
    if not 2 <= dof <= MAX_SYNTHETIC_DOF:
        raise ValueError(f"a synthetic arm has 2..{MAX_SYNTHETIC_DOF} joints, not {dof}")


def joint_names(dof: int) -> tuple[str, ...]:
    """Shoulder, elbows and wrist of a ``dof``-joint arm: ``S, E, W`` for three joints."""
    _check_dof(dof)
    elbows = ("E",) if dof == 3 else tuple(f"E{i}" for i in range(1, dof - 1))
    return ("S", *elbows, "W")


def motor_terminals(dof: int) -> tuple[tuple[str, int, int], ...]:
    """``(terminal, joint, delta)`` of every motor terminal, in Table 1's order."""
    return tuple((f"{name}{sign}", joint, delta)
                 for joint, name in enumerate(joint_names(dof))
                 for sign, delta in (("p", 1), ("m", -1)))


def synthetic_primitives(dof: int) -> PrimitiveSet:
    """Table 2's functions over ``2 * dof`` motor and the six sensing terminals."""
    motors = tuple(name for name, _, _ in motor_terminals(dof))
    if motors == REACHING.terminals[:len(motors)]:
        return REACHING  # three joints: Table 1 itself
    return PrimitiveSet(name=f"reaching-{dof}dof", functions=dict(REACHING.functions),
                        terminals=(*motors, *SENSING_TERMINALS))


class SyntheticArm:
    """A ``dof``-joint planar arm in ``world``: kinematics, collisions, cached observations.

    ``links``: link lengths, px (default ``dof`` equal links with the world's total reach).
    """

    def __init__(self, world: World, dof: int, links: Sequence[float] | None = None) -> None:
        _check_dof(dof)
        reach = sum(world.links)
        self.world = world
        self.dof = dof
        self.links: tuple[float, ...] = (tuple(float(v) for v in links) if links is not None
                                         else (reach / dof,) * dof)
        if len(self.links) != dof or not all(v > 0 for v in self.links):
            raise ValueError(f"a {dof}-joint arm needs {dof} positive link lengths, "
                             f"got {list(self.links)}")
        self._collisions = ArmGeometry(world)
        self._cache: dict[tuple[int, ...], ArmObservation] = {}

    @property
    def capacity(self) -> int:
        """Distinct configurations, ``60 ** dof``."""
        return POSITIONS_PER_JOINT ** self.dof

    @property
    def start(self) -> tuple[int, ...]:
        """Where evaluations start: the world's shoulder, elbow and wrist positions on the
        first, second and last joint, every joint between them straight."""
        s, e, w = self.world.start
        middle = (_STRAIGHT,) * (self.dof - 3) if self.dof > 3 else ()
        return (s, w) if self.dof == 2 else (s, e, *middle, w)

    def check(self, config: Sequence[int]) -> tuple[int, ...]:
        """``config`` as a tuple, after checking it has ``dof`` positions in range."""
        key = tuple(int(v) for v in config)
        if len(key) != self.dof or not all(0 <= v < POSITIONS_PER_JOINT for v in key):
            raise ValueError(f"a configuration of this arm is {self.dof} positions in "
                             f"0..{POSITIONS_PER_JOINT - 1}, got {list(config)}")
        return key

    def points(self, config: Sequence[int]) -> tuple[tuple[float, float], ...]:
        """The ``dof + 1`` mark positions (base, every joint, the hand's tip), px."""
        x, y = self.world.base
        marks = [(x, y)]
        angle = math.radians(180.0 - STEP_DEGREES * config[0])
        for joint, length in enumerate(self.links):
            if joint:
                angle += math.radians(-STEP_DEGREES * (config[joint] - _STRAIGHT))
            x += length * math.cos(angle)
            y -= length * math.sin(angle)
            marks.append((x, y))
        return tuple(marks)

    def observe(self, config: Sequence[int]) -> ArmObservation:
        """The ideal camera's observation at ``config`` (cached)."""
        key = tuple(config)
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        key = self.check(config)
        marks = self.points(key)
        tx, ty = self.world.target
        ex, ey = marks[-1]
        # ArmObservation holds marks and positions of any length; its Config annotation
        # names the three joints of the real arm.
        obs = ArmObservation(config=key, points=marks,  # type: ignore[arg-type]
                             hit=self._collisions.hits(marks),
                             see=self._collisions.sees(marks[-1]),
                             distance=math.hypot(ex - tx, ey - ty))
        self._cache[key] = obs
        return obs
