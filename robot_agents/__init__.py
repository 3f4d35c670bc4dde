"""Robots behind one interface: the ideal simulated arm, its worlds, the emulated and real arm."""

from typing import TYPE_CHECKING, Any

from ._arm import (
    GRID_AFTER_MISSES,
    LINK_RADIUS,
    ArmGeometry,
    ArmObservation,
    Config,
    config_index,
    index_config,
)
from ._cspace import (
    SOLUTION_PX,
    CSpaceReport,
    analyse_cspace,
    effector_distances,
    free_configurations,
    greedy_rollout,
    joint_marks,
    neighbours,
    reachable_configurations,
    shortest_free_path,
    solutions,
)
from ._errors import (
    CalibrationError,
    JointLimitError,
    RobotError,
    RobotIOError,
    RobotStateError,
    SerialProtocolError,
    VisionError,
    WorldFileError,
)
from ._grid import GRID_MARGIN, CollisionGrid, classify_grid
from ._gridcache import CACHE_ENV, GRID_FORMAT, cache_dir, cached_grid, load_cached_grid
from ._robot import ArmRobot, MotorCommand, Robot, RobotInfo, SimArm
from ._synthetic import (
    MAX_SYNTHETIC_DOF,
    SENSING_TERMINALS,
    SyntheticArm,
    joint_names,
    motor_terminals,
    synthetic_primitives,
)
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
    "AGENT_DRIVERS",
    "BOARD_PATTERN",
    "CACHE_ENV",
    "DEFAULT_LINKS",
    "EMULATED_DEVICES",
    "GRID_AFTER_MISSES",
    "GRID_FORMAT",
    "GRID_MARGIN",
    "LINK_RADIUS",
    "MAX_SYNTHETIC_DOF",
    "POSITIONS_PER_JOINT",
    "SENSING_TERMINALS",
    "SOLUTION_PX",
    "SSC32",
    "STEP_DEGREES",
    "AgentArm",
    "ArmGeometry",
    "ArmObservation",
    "ArmRobot",
    "ArmVision",
    "CSpaceReport",
    "CalibrationError",
    "CameraCalibration",
    "CameraModel",
    "CameraSource",
    "CollisionGrid",
    "Config",
    "DeviceEmulator",
    "EmulatedArm",
    "EmulatedRig",
    "JointLimitError",
    "JointServo",
    "Maestro",
    "MaestroProtocol",
    "MjpegServer",
    "MotorCommand",
    "NoiseModel",
    "PhysicalArm",
    "PhysicalSettings",
    "PtyPort",
    "RealClock",
    "Rect",
    "RigCamera",
    "RigDriver",
    "Robot",
    "RobotError",
    "RobotIOError",
    "RobotInfo",
    "RobotStateError",
    "SSC32Protocol",
    "Scene",
    "SerialProtocolError",
    "SerialServoDriver",
    "ServoBank",
    "ServoDriver",
    "ServoMap",
    "SimArm",
    "StopGuard",
    "SyntheticArm",
    "VideoCaptureCamera",
    "VirtualClock",
    "VisionConfig",
    "VisionError",
    "VisionReading",
    "World",
    "WorldFileError",
    "analyse_cspace",
    "cache_dir",
    "cached_grid",
    "calibrate_camera",
    "calibrate_from",
    "camera_source",
    "classify_grid",
    "collect_board_views",
    "config_index",
    "effector_distances",
    "find_board",
    "find_world",
    "free_configurations",
    "greedy_rollout",
    "index_config",
    "joint_marks",
    "joint_names",
    "load_cached_grid",
    "load_or_calibrate",
    "load_servo_map",
    "load_world",
    "motor_terminals",
    "neighbours",
    "open_driver",
    "parse_world",
    "reachable_configurations",
    "same_workspace",
    "shortest_free_path",
    "solutions",
    "synthetic_primitives",
]

# Hardware, cameras and vision load OpenCV and pyserial: imported on first use, so that the
# simulated robots stay light.
_LAZY = {
    "AGENT_DRIVERS": "._agent",
    "AgentArm": "._agent",
    "calibrate_from": "._agent",
    "camera_source": "._agent",
    "load_or_calibrate": "._agent",
    "load_servo_map": "._agent",
    "open_driver": "._agent",
    "same_workspace": "._agent",
    "BOARD_PATTERN": "._calibration",
    "CameraCalibration": "._calibration",
    "calibrate_camera": "._calibration",
    "collect_board_views": "._calibration",
    "find_board": "._calibration",
    "EMULATED_DEVICES": "._device_emulators",
    "DeviceEmulator": "._device_emulators",
    "MaestroProtocol": "._device_emulators",
    "PtyPort": "._device_emulators",
    "SSC32Protocol": "._device_emulators",
    "CameraModel": "._emulated",
    "EmulatedArm": "._emulated",
    "EmulatedRig": "._emulated",
    "NoiseModel": "._emulated",
    "RigCamera": "._emulated",
    "RigDriver": "._emulated",
    "ServoBank": "._emulated",
    "Maestro": "._maestro",
    "MjpegServer": "._mjpeg",
    "CameraSource": "._physical",
    "PhysicalArm": "._physical",
    "PhysicalSettings": "._physical",
    "RealClock": "._physical",
    "VideoCaptureCamera": "._physical",
    "VirtualClock": "._physical",
    "SerialServoDriver": "._serial_base",
    "ServoDriver": "._serial_base",
    "StopGuard": "._serial_base",
    "JointServo": "._servo_map",
    "ServoMap": "._servo_map",
    "SSC32": "._ssc32",
    "ArmVision": "._vision",
    "Scene": "._vision",
    "VisionConfig": "._vision",
    "VisionReading": "._vision",
}

if TYPE_CHECKING:
    from ._agent import (
        AGENT_DRIVERS,
        AgentArm,
        calibrate_from,
        camera_source,
        load_or_calibrate,
        load_servo_map,
        open_driver,
        same_workspace,
    )
    from ._calibration import (
        BOARD_PATTERN,
        CameraCalibration,
        calibrate_camera,
        collect_board_views,
        find_board,
    )
    from ._device_emulators import (
        EMULATED_DEVICES,
        DeviceEmulator,
        MaestroProtocol,
        PtyPort,
        SSC32Protocol,
    )
    from ._emulated import (
        CameraModel,
        EmulatedArm,
        EmulatedRig,
        NoiseModel,
        RigCamera,
        RigDriver,
        ServoBank,
    )
    from ._maestro import Maestro
    from ._mjpeg import MjpegServer
    from ._physical import (
        CameraSource,
        PhysicalArm,
        PhysicalSettings,
        RealClock,
        VideoCaptureCamera,
        VirtualClock,
    )
    from ._serial_base import SerialServoDriver, ServoDriver, StopGuard
    from ._servo_map import JointServo, ServoMap
    from ._ssc32 import SSC32
    from ._vision import ArmVision, Scene, VisionConfig, VisionReading


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'robot_agents' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value
