"""Robots behind one interface: the ideal simulated arm, its worlds, and (later) hardware."""

from ._arm import LINK_RADIUS, ArmGeometry, ArmObservation, Config, config_index, index_config
from ._errors import RobotError, RobotIOError, RobotStateError, WorldFileError
from ._robot import ArmRobot, MotorCommand, Robot, RobotInfo, SimArm
from ._world import (
    DEFAULT_LINKS,
    POSITIONS_PER_JOINT,
    STEP_DEGREES,
    Rect,
    World,
    find_world,
    load_world,
    parse_world,
)

__all__ = [
    "DEFAULT_LINKS",
    "LINK_RADIUS",
    "POSITIONS_PER_JOINT",
    "STEP_DEGREES",
    "ArmGeometry",
    "ArmObservation",
    "ArmRobot",
    "Config",
    "MotorCommand",
    "Rect",
    "Robot",
    "RobotError",
    "RobotIOError",
    "RobotInfo",
    "RobotStateError",
    "SimArm",
    "World",
    "WorldFileError",
    "config_index",
    "find_world",
    "index_config",
    "load_world",
    "parse_world",
]
