"""Errors of the robot agents.

Exception tree::

    RobotError                    anything a robot or its world refuses
    ├── WorldFileError            an environment file that does not parse (names the line)
    ├── RobotStateError           a call out of order (says which call must come first)
    ├── RobotHalted               the robot was halted on purpose (a signal, its run's end)
    ├── RobotIOError              a device, port or camera failed underneath
    │   └── SerialProtocolError   a servo controller answered wrongly or not in time
    ├── JointLimitError           a servo position outside the calibration table or joint limits
    ├── VisionError               a camera frame in which the arm's marks cannot be found
    └── CalibrationError          too few views of the chessboard, or a bad calibration file
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "JointLimitError",
    "RobotError",
    "RobotHalted",
    "RobotIOError",
    "RobotStateError",
    "SerialProtocolError",
    "VisionError",
    "WorldFileError",
]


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


class RobotHalted(RobotError):
    """The robot was halted on purpose (a signal, the end of its run): it refuses to move, so
    that a running evaluation ends between two moves. Not a failure of the robot."""


class RobotIOError(RobotError):
    """The robot's hardware (serial port, camera, emulator) failed."""


class SerialProtocolError(RobotIOError):
    """A servo controller sent bytes its protocol does not allow, or fewer than asked in time."""


class JointLimitError(RobotError, ValueError):
    """A servo position or pulse width outside the calibration table or the joint limits."""


class VisionError(RobotError):
    """A frame is not a valid observation (marks missing or ambiguous); grab another frame."""


class CalibrationError(RobotError):
    """The camera could not be calibrated, or a stored calibration does not load."""
