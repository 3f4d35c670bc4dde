"""The interface every robot implements, and the ideal simulated arm behind it.

A robot is driven as ``reset()`` -> ``apply(command)`` ... -> ``stop()`` -> ``close()``.
For the arm a command is a :class:`MotorCommand` (one joint, one step either way), or a
position-controlled :meth:`ArmRobot.move_to` of one configuration.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from ._arm import ArmGeometry, ArmObservation, Config
from ._errors import RobotStateError
from ._world import POSITIONS_PER_JOINT, World

__all__ = ["ArmRobot", "MotorCommand", "Robot", "RobotInfo", "SimArm"]


@dataclass(frozen=True)
class RobotInfo:
    """What a robot says about itself."""

    robot_id: str
    """Unique id of this robot (one physical device or one simulator instance)."""
    model: str
    """Robot model, e.g. ``arm3``."""
    physical: bool
    """True for hardware (or its emulation): its moves cost robot time."""
    dof: int
    """Degrees of freedom."""
    positions: int
    """Servo positions per joint."""
    world: str
    """Environment name the robot works in."""
    calibration: str
    """Calibration class; robots share a memo space only within one class."""


@dataclass(frozen=True)
class MotorCommand:
    """Move one joint by one servo step."""

    joint: int
    """0 shoulder, 1 elbow, 2 wrist."""
    delta: int
    """+1 (clockwise, the ``p`` terminals) or -1 (counterclockwise, the ``m`` terminals)."""


class Robot(ABC):
    """One robot, simulated or physical."""

    @abstractmethod
    def describe(self) -> RobotInfo:
        """Model, degrees of freedom, positions and memo space of this robot."""

    @abstractmethod
    def reset(self) -> ArmObservation:
        """Go to the world's start configuration; must be called before ``apply``."""

    @abstractmethod
    def apply(self, command: MotorCommand) -> ArmObservation:
        """Execute one motor command and return what is observed afterwards."""

    @abstractmethod
    def sense(self) -> ArmObservation:
        """Observe without moving."""

    def stop(self) -> None:  # noqa: B027 - optional hook, a no-op for simulators
        """Stop all motion at once; always safe to call."""

    def close(self) -> None:  # noqa: B027 - optional hook, a no-op for simulators
        """Release the hardware; the robot cannot be used afterwards."""


class ArmRobot(Robot):
    """A 3-DOF arm: adds position-controlled moves of one configuration."""

    world: World

    @abstractmethod
    def move_to(self, config: Config) -> ArmObservation:
        """Drive the servos to ``config`` and observe; a hit leaves the arm where it was."""

    @property
    @abstractmethod
    def config(self) -> Config:
        """Where the arm is now."""


class SimArm(ArmRobot):
    """The ideal model: exact kinematics and pymunk collisions (the seed's off-line simulator)."""

    def __init__(self, world: World, robot_id: str = "sim-0",
                 geometry: ArmGeometry | None = None) -> None:
        self.world = world
        self.geometry = geometry or ArmGeometry(world)
        self.robot_id = robot_id
        self._config: Config | None = None

    def describe(self) -> RobotInfo:
        return RobotInfo(robot_id=self.robot_id, model="arm3", physical=False, dof=3,
                         positions=POSITIONS_PER_JOINT, world=self.world.name,
                         calibration="ideal")

    @property
    def config(self) -> Config:
        if self._config is None:
            raise RobotStateError("the arm has no position yet: call reset() first")
        return self._config

    def reset(self) -> ArmObservation:
        self._config = self.world.start
        return self.geometry.observe(self._config)

    def sense(self) -> ArmObservation:
        return self.geometry.observe(self.config)

    def apply(self, command: MotorCommand) -> ArmObservation:
        if command.joint not in (0, 1, 2) or command.delta not in (-1, 1):
            raise ValueError(f"bad motor command {command}: joint 0..2, delta +1 or -1")
        target = list(self.config)
        target[command.joint] += command.delta
        if not 0 <= target[command.joint] < POSITIONS_PER_JOINT:
            return self.sense()
        return self.move_to((target[0], target[1], target[2]))

    def move_to(self, config: Config) -> ArmObservation:
        obs = self.geometry.observe(config)
        if not obs.hit:
            self._config = obs.config
        return obs
