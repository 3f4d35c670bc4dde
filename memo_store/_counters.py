"""The per-space counters a memo client accumulates and reports to the store."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from schemas import Fields, SchemaError

__all__ = ["COUNTS", "TIMES", "Counters"]

COUNTS = ("lookups", "hits", "misses", "physical_moves", "virtual_moves", "sync_moves")
"""Integer counters, in wire order."""
TIMES = ("robot_time_s", "estimated_time_without_memo_s", "compute_s")
"""Time counters, seconds."""
_BIG = 10**15
_LONG = 1e12


@dataclass(frozen=True)
class Counters:
    """What one client did in one space; reports carry increments of these."""

    lookups: int = 0
    """Requested motor effects (each program move and each evaluation's start)."""
    hits: int = 0
    """Look-ups the memo answered."""
    misses: int = 0
    """Look-ups the memo could not answer (each cost one physical move)."""
    physical_moves: int = 0
    """Robot moves that observed an unknown configuration."""
    virtual_moves: int = 0
    """Moves answered from the memo, without moving the robot."""
    sync_moves: int = 0
    """Robot moves along known-free configurations to where the program virtually was."""
    robot_time_s: float = 0.0
    """Robot time of the physical and sync moves, s."""
    estimated_time_without_memo_s: float = 0.0
    """Robot time had every look-up been a physical move, s."""
    compute_s: float = 0.0
    """Wall time spent outside robot motion (interpreting, look-ups, messaging), s."""

    def __add__(self, other: Counters) -> Counters:
        return Counters(**{f.name: getattr(self, f.name) + getattr(other, f.name)
                           for f in fields(self)})

    def __sub__(self, other: Counters) -> Counters:
        return Counters(**{f.name: getattr(self, f.name) - getattr(other, f.name)
                           for f in fields(self)})

    def is_zero(self) -> bool:
        return all(getattr(self, f.name) == 0 for f in fields(self))

    def to_wire(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_wire(cls, value: Any, where: str) -> Counters:
        f = Fields(value, where)
        values: dict[str, Any] = {name: f.int(name, lo=0, hi=_BIG, default=0)
                                  for name in COUNTS}
        values.update({name: f.float(name, lo=0.0, hi=_LONG, default=0.0) for name in TIMES})
        counters = cls(**values)
        if counters.hits + counters.misses != counters.lookups:
            raise SchemaError(f"{where}: hits + misses ({counters.hits} + {counters.misses}) "
                              f"must equal lookups ({counters.lookups})")
        return counters
