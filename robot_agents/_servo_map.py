"""The servo calibration: servo position (0..59) <-> pulse width, joint limits, maximum rate.

A hobby servo turns about 90 degrees per 1000 us of pulse width (SSC-32 manual), so one servo
position of 3 degrees is 100/3 us and position 30 (a straight elbow or wrist, the shoulder
pointing up) sits at the 1500 us centre. :meth:`JointServo.linear` builds that table; a real arm
replaces it by the measured pulse width of every position.
"""

from __future__ import annotations

import hashlib
import json
import operator
from collections.abc import Sequence
from dataclasses import dataclass

from ._errors import JointLimitError
from ._world import POSITIONS_PER_JOINT

__all__ = ["CENTER_US", "US_PER_POSITION", "JointServo", "ServoMap"]

CENTER_US = 1500.0
"""Pulse width of servo position 30, us."""
US_PER_POSITION = 100.0 / 3.0
"""Pulse-width change of one 3-degree servo position, us (1000 us per 90 degrees)."""
_CENTER_POSITION = POSITIONS_PER_JOINT // 2


@dataclass(frozen=True)
class JointServo:
    """One joint's servo: where it is plugged in and how positions map to pulse widths."""

    channel: int
    """Controller output the servo is plugged into (0-based)."""
    pulses_us: tuple[float, ...]
    """Calibration table: the pulse width of each servo position 0..59, us; strictly monotonic."""
    min_us: float = 500.0
    """Joint limit: the smallest pulse width ever sent, us."""
    max_us: float = 2500.0
    """Joint limit: the largest pulse width ever sent, us."""
    max_rate_us_per_s: float = 2000.0
    """Fastest allowed pulse-width change, us/s (2000 us/s is 180 degrees per second)."""

    def __post_init__(self) -> None:
        if self.channel < 0:
            raise ValueError(f"servo channel must be >= 0, got {self.channel}")
        if len(self.pulses_us) != POSITIONS_PER_JOINT:
            raise ValueError(f"the calibration table needs {POSITIONS_PER_JOINT} pulse widths, "
                             f"got {len(self.pulses_us)}")
        steps = [b - a for a, b in zip(self.pulses_us, self.pulses_us[1:], strict=False)]
        if not (all(s > 0 for s in steps) or all(s < 0 for s in steps)):
            raise ValueError("the calibration table must be strictly increasing or decreasing")
        if not (0 < self.min_us < self.max_us):
            raise ValueError(f"joint limits need 0 < min_us < max_us, got {self.min_us}, "
                             f"{self.max_us}")
        if self.max_rate_us_per_s <= 0:
            raise ValueError("max_rate_us_per_s must be positive")

    @classmethod
    def linear(cls, channel: int, *, center_us: float = CENTER_US,
               us_per_position: float = US_PER_POSITION, reverse: bool = False,
               min_us: float = 500.0, max_us: float = 2500.0,
               max_rate_us_per_s: float = 2000.0) -> JointServo:
        """The nominal table: ``center_us`` at position 30, ``us_per_position`` per step."""
        sign = -1.0 if reverse else 1.0
        # Rounded to a picosecond so that 30 steps of 100/3 us land exactly on 500 us.
        table = tuple(round(center_us + sign * us_per_position * (p - _CENTER_POSITION), 6)
                      for p in range(POSITIONS_PER_JOINT))
        return cls(channel, table, min_us, max_us, max_rate_us_per_s)

    def pulse(self, position: int) -> float:
        """Pulse width of ``position``, us; refuses positions outside the table or limits."""
        try:
            index = operator.index(position)
        except TypeError:
            index = -1
        if not 0 <= index < POSITIONS_PER_JOINT:
            raise JointLimitError(f"servo position {position!r} on channel {self.channel} is not "
                                  f"a whole number 0..{POSITIONS_PER_JOINT - 1}")
        pulse = self.pulses_us[index]
        if not self.min_us <= pulse <= self.max_us:
            raise JointLimitError(f"position {index} on channel {self.channel} needs "
                                  f"{pulse:.0f} us, outside the joint limits {self.min_us:.0f}.."
                                  f"{self.max_us:.0f} us: widen the limits or recalibrate")
        return pulse

    def position(self, pulse_us: float) -> float:
        """Inverse of the table: the (fractional) servo position of a pulse width."""
        table = self.pulses_us
        flip = table[0] > table[-1]
        xs = table[::-1] if flip else table
        p = float(_interp(pulse_us, xs))
        return POSITIONS_PER_JOINT - 1 - p if flip else p

    def seconds_between(self, a_us: float, b_us: float) -> float:
        """Shortest time the rate limit allows to go from ``a_us`` to ``b_us``, s."""
        return abs(b_us - a_us) / self.max_rate_us_per_s


def _interp(value: float, xs: Sequence[float]) -> float:
    """Index of ``value`` in the increasing ``xs``, linear inside, extrapolated at the ends."""
    if value <= xs[0]:
        return (value - xs[0]) / (xs[1] - xs[0])
    if value >= xs[-1]:
        n = len(xs) - 1
        return n + (value - xs[n]) / (xs[n] - xs[n - 1])
    lo, hi = 0, len(xs) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= value:
            lo = mid
        else:
            hi = mid
    return lo + (value - xs[lo]) / (xs[hi] - xs[lo])


@dataclass(frozen=True)
class ServoMap:
    """The servos of all joints, in joint order (shoulder, elbow, wrist)."""

    joints: tuple[JointServo, ...]
    """One entry per joint."""

    def __post_init__(self) -> None:
        channels = [j.channel for j in self.joints]
        if len(set(channels)) != len(channels):
            raise ValueError(f"two joints share a servo channel: {channels}")

    @classmethod
    def default(cls, channels: Sequence[int] = (0, 1, 2)) -> ServoMap:
        """The nominal calibration of the seed's arm on ``channels``."""
        return cls(tuple(JointServo.linear(c) for c in channels))

    @property
    def channels(self) -> tuple[int, ...]:
        """Controller channel of each joint."""
        return tuple(j.channel for j in self.joints)

    def pulses(self, config: Sequence[int]) -> tuple[float, ...]:
        """Pulse widths of a configuration, us (refuses out-of-limit positions)."""
        if len(config) != len(self.joints):
            raise JointLimitError(f"a configuration has {len(self.joints)} positions, "
                                  f"got {len(config)}")
        return tuple(j.pulse(p) for j, p in zip(self.joints, config, strict=True))

    def positions(self, pulses: Sequence[float]) -> tuple[float, ...]:
        """Fractional servo positions of measured pulse widths."""
        return tuple(j.position(p) for j, p in zip(self.joints, pulses, strict=True))

    def seconds_between(self, a: Sequence[float], b: Sequence[float]) -> float:
        """Shortest time every joint's rate limit allows between two sets of pulses, s."""
        return max(j.seconds_between(x, y) for j, x, y in zip(self.joints, a, b, strict=True))

    def worst_case_seconds(self) -> float:
        """Time of a full-range move of the slowest joint, s (used when the start is unknown)."""
        return max(j.seconds_between(min(j.pulses_us), max(j.pulses_us)) for j in self.joints)

    def to_dict(self) -> dict[str, object]:
        """Plain-data form (JSON)."""
        return {"joints": [{"channel": j.channel, "pulses_us": list(j.pulses_us),
                            "min_us": j.min_us, "max_us": j.max_us,
                            "max_rate_us_per_s": j.max_rate_us_per_s} for j in self.joints]}

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> ServoMap:
        """Inverse of :meth:`to_dict`; raises ValueError naming what is wrong."""
        joints = data.get("joints")
        if not isinstance(joints, list):
            raise ValueError("a servo map needs a 'joints' list")
        try:
            return cls(tuple(JointServo(int(j["channel"]), tuple(float(v) for v in j["pulses_us"]),
                                        float(j["min_us"]), float(j["max_us"]),
                                        float(j["max_rate_us_per_s"])) for j in joints))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"bad servo map entry: {exc}") from exc

    def fingerprint(self) -> str:
        """Short stable id of the calibration table (part of a robot's calibration class)."""
        rounded = [[j.channel, [round(v, 1) for v in j.pulses_us]] for j in self.joints]
        digest = hashlib.sha256(json.dumps(rounded).encode()).hexdigest()
        return digest[:8]
