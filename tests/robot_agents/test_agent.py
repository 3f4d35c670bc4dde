"""The hardware side of ``evofleet agent``: exclusive ports, calibration files, the halted arm."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robot_agents import (
    AgentArm,
    CalibrationError,
    CameraCalibration,
    CameraSource,
    EmulatedRig,
    JointServo,
    NoiseModel,
    PhysicalSettings,
    PtyPort,
    RigCamera,
    RigDriver,
    RobotHalted,
    RobotIOError,
    ServoMap,
    VirtualClock,
    calibrate_camera,
    camera_source,
    load_or_calibrate,
    load_servo_map,
    open_driver,
    parse_world,
    same_workspace,
)

from .test_device_emulators import WORLD_TEXT

WORLD = parse_world(WORLD_TEXT, name="test")
QUICK = PhysicalSettings(move_ms=200.0, reset_ms=200.0, settle_s=0.0)


def test_a_second_driver_on_the_same_port_is_refused() -> None:
    port = PtyPort()
    try:
        first = open_driver("ssc32", port.path)
        try:
            with pytest.raises(RobotIOError, match="held by another process"):
                open_driver("maestro", port.path)
        finally:
            first.close()
        open_driver("ssc32", port.path).close()  # free again once the first let go
    finally:
        port.close()


def test_unknown_driver_and_camera_sources() -> None:
    with pytest.raises(ValueError, match="ssc32, maestro"):
        open_driver("dynamixel", "/dev/null")
    assert camera_source("0") == 0 and camera_source(" 2 ") == 2
    assert camera_source("http://127.0.0.1:1/camera.mjpg") == "http://127.0.0.1:1/camera.mjpg"


def test_servo_maps_load_from_json_and_bad_ones_say_how(tmp_path: Path) -> None:
    servos = ServoMap((JointServo.linear(3), JointServo.linear(4, reverse=True),
                       JointServo.linear(5, center_us=1520.0)))
    path = tmp_path / "servos.json"
    path.write_text(json.dumps(servos.to_dict()))
    assert load_servo_map(path) == servos
    path.write_text('{"joints": [{"channel": 0}]}')
    with pytest.raises(CalibrationError, match="pulses_us"):
        load_servo_map(path)


def test_a_calibration_is_needed_and_a_missing_file_says_how(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="--calibrate-from"):
        load_or_calibrate(None, None)
    with pytest.raises(CalibrationError, match="no calibration file"):
        load_or_calibrate(tmp_path / "camera.json", None)


def test_workspaces_compare_geometry_not_names() -> None:
    renamed = parse_world(WORLD_TEXT, name="elsewhere")
    moved = parse_world(WORLD_TEXT.replace("target 231.4 80.2 5", "target 200 80 5"))
    assert same_workspace(WORLD, renamed) and not same_workspace(WORLD, moved)


class GlitchyCamera(CameraSource):
    """The rig's camera, every other frame black."""

    def __init__(self, rig: EmulatedRig) -> None:
        self.camera = RigCamera(rig)
        self.reads = 0

    def read(self) -> np.ndarray:
        self.reads += 1
        frame = self.camera.read()
        return np.zeros_like(frame) if self.reads % 2 else frame


@pytest.fixture(scope="module")
def rig_calibration() -> CameraCalibration:
    rig = EmulatedRig(WORLD, NoiseModel.ideal(), 0, VirtualClock())
    pattern = RigCamera(rig, calibration_pattern=True)
    return calibrate_camera([pattern.read() for _ in range(rig.calibration_views)])


def agent_arm(calibration: CameraCalibration, glitchy: bool = False) -> AgentArm:
    rig = EmulatedRig(WORLD, NoiseModel.ideal(), 0, VirtualClock())
    camera = GlitchyCamera(rig) if glitchy else RigCamera(rig)
    return AgentArm(WORLD, RigDriver(rig), camera, calibration,
                    robot_id="arm-t", settings=QUICK, clock=rig.clock)


def test_unreadable_frames_are_counted_and_retried(rig_calibration: CameraCalibration) -> None:
    arm = agent_arm(rig_calibration, glitchy=True)
    arm.reset()
    obs = arm.move_to((31, 30, 30))
    assert obs.config == (31, 30, 30) and not obs.hit
    assert arm.invalid_frames >= 2  # one black frame before each good one


def test_a_halted_arm_stops_and_refuses_to_move(rig_calibration: CameraCalibration) -> None:
    arm = agent_arm(rig_calibration)
    arm.reset()
    stops = arm.driver.stop_attempts
    arm.halt("signal")
    assert arm.driver.stop_attempts == stops + 1
    with pytest.raises(RobotHalted, match=r"halted \(signal\)"):
        arm.move_to((31, 30, 30))
    with pytest.raises(RobotHalted, match="halted"):
        arm.sense()
