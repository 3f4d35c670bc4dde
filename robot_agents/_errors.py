"""Errors of the robot agents.

Exception tree::

    RobotError                    anything a robot or its world refuses
    ├── WorldFileError            an environment file that does not parse (names the line)
    ├── RobotStateError           a call out of order (says which call must come first)
    └── RobotIOError              a device, port or camera failed underneath
"""

from __future__ import annotations

__all__ = ["RobotError", "RobotIOError", "RobotStateError", "WorldFileError"]


class RobotError(RuntimeError):
    """Base of every error raised by robot_agents."""


class WorldFileError(RobotError, ValueError):
    """An environment file is malformed; ``line`` is 1-based (0 when the whole file is wrong)."""

    def __init__(self, path: str, line: int, reason: str) -> None:
        where = f"{path}:{line}" if line else path
        super().__init__(f"{where}: {reason}")
        self.path = path
        self.line = line
        self.reason = reason


class RobotStateError(RobotError):
    """A robot method was called out of order."""


class RobotIOError(RobotError):
    """The robot's hardware (serial port, camera, emulator) failed."""
