"""Memo spaces: which observations are interchangeable, and how their keys are numbered.

A space is one robot model in one environment at one calibration class, with simulated and
physical observations always in different spaces. Its keys are the configurations of a grid of
``dof`` joints with ``positions`` servo positions each, so its capacity is finite and declared:
``positions ** dof`` (the 3-DOF arm: 60^3 = 216,000). Its ``tolerance`` is how far an observed
mark may lie from what the memo holds before the observation counts as a disagreement.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

from schemas import Fields, SchemaError, is_name

__all__ = ["DEFAULT_TOLERANCE", "MAX_CAPACITY", "SpaceSpec", "space_name"]

MAX_CAPACITY = 2**62
"""Largest grid a space may declare (keys are numbered in a 64-bit integer)."""
DEFAULT_TOLERANCE = 10.0
"""Default :attr:`SpaceSpec.tolerance`, px: above the noise of a robot seeing one configuration
again (the emulated arm at noise level 1, with servo error, backlash from either side and
centroid noise, stays within ~7 px), about a shoulder step at the hand (~9 px)."""
MAX_TOLERANCE = 1e6


def space_name(model: str, world: str, calibration: str, physical: bool) -> str:
    """The conventional name: ``<model>.<world>.<calibration>.<phys|sim>``."""
    return f"{model}.{world}.{calibration}.{'phys' if physical else 'sim'}"


@dataclass(frozen=True)
class SpaceSpec:
    """What a space holds; two robots share a space only when their specs are equal."""

    name: str
    """Space name, used in key expressions (letters, digits, '-', '_', '.'; at most 64)."""
    model: str = "arm3"
    """Robot model, e.g. ``arm3``."""
    world: str = ""
    """Environment the observations were made in (name, and a digest of its geometry)."""
    calibration: str = "ideal"
    """Calibration class of the robots."""
    physical: bool = False
    """True: only observations of physical robots; False: only of simulated ones."""
    dof: int = 3
    """Joints in a key."""
    positions: int = 60
    """Servo positions per joint; a key's values are ``0 .. positions - 1``."""
    marks: int = 4
    """Image points in an observation's effect (the arm: shoulder, elbow, wrist, hand tip)."""
    tolerance: float = DEFAULT_TOLERANCE
    """Farthest an observed mark may lie from the entry's mean, px, and still agree with it;
    beyond it (or with the other hit flag) the observation is recorded as a disagreement."""

    def __post_init__(self) -> None:
        if not is_name(self.name):
            raise SchemaError(f"space name {self.name!r} must be 1..64 letters, digits, "
                              "'-', '_' or '.'")
        for label in ("model", "world", "calibration"):
            value = getattr(self, label)
            if not isinstance(value, str) or len(value) > 128:
                raise SchemaError(f"space {label} must be a string of at most 128 characters")
        if not 1 <= self.dof <= 32 or not 2 <= self.positions <= 65536:
            raise SchemaError("space needs 1..32 joints of 2..65536 positions")
        if not 1 <= self.marks <= 64:
            raise SchemaError("space needs 1..64 image marks per observation")
        if (not isinstance(self.tolerance, int | float) or isinstance(self.tolerance, bool)
                or not math.isfinite(self.tolerance)
                or not 0.0 <= self.tolerance <= MAX_TOLERANCE):
            raise SchemaError(f"space tolerance must be a number of px in 0..{MAX_TOLERANCE:g}")
        if self.positions ** self.dof > MAX_CAPACITY:
            raise SchemaError(f"space grid {self.positions}^{self.dof} exceeds {MAX_CAPACITY}")

    @property
    def capacity(self) -> int:
        """Number of distinct keys, configurations."""
        return self.positions ** self.dof

    def index(self, key: Sequence[int]) -> int:
        """Flat number of a key (mixed radix, first joint most significant)."""
        flat = 0
        for value in key:
            flat = flat * self.positions + value
        return flat

    def key(self, index: int) -> tuple[int, ...]:
        """Inverse of :meth:`index`."""
        values = []
        for _ in range(self.dof):
            index, value = divmod(index, self.positions)
            values.append(value)
        return tuple(reversed(values))

    def check_key(self, value: Any, where: str) -> tuple[int, ...]:
        """Validate a key from the wire: ``dof`` integers in ``0 .. positions - 1``."""
        if (not isinstance(value, list | tuple) or len(value) != self.dof
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
            raise SchemaError(f"{where}: a key of space {self.name!r} must be {self.dof} "
                              f"integers, got {_shown(value)}")
        if not all(0 <= v < self.positions for v in value):
            raise SchemaError(f"{where}: key {list(value)} out of range: each value must be in "
                              f"0..{self.positions - 1}")
        return tuple(value)

    def to_wire(self) -> dict[str, Any]:
        return {**asdict(self), "capacity": self.capacity}

    @classmethod
    def from_wire(cls, value: Any, where: str) -> SpaceSpec:
        f = Fields(value, where)
        spec = cls(name=f.str("name", max_len=64, pattern=is_name),
                   model=f.str("model", max_len=128),
                   world=f.str("world", max_len=128, default=""),
                   calibration=f.str("calibration", max_len=128),
                   physical=f.bool("physical"),
                   dof=f.int("dof", lo=1, hi=32),
                   positions=f.int("positions", lo=2, hi=65536),
                   marks=f.int("marks", lo=1, hi=64),
                   tolerance=f.float("tolerance", lo=0.0, hi=MAX_TOLERANCE,
                                     default=DEFAULT_TOLERANCE))
        if "capacity" in f.data and f.data["capacity"] != spec.capacity:
            raise SchemaError(f"{where}: capacity {f.data['capacity']!r} does not match "
                              f"{spec.positions}^{spec.dof} = {spec.capacity}")
        return spec


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
