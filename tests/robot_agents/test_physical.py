"""PhysicalArm on the hardware's code path: pyserial on the emulator's pty, cv2 on its stream."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from robot_agents import (
    SSC32,
    ArmGeometry,
    CameraCalibration,
    CameraSource,
    Maestro,
    PhysicalArm,
    PhysicalSettings,
    RobotIOError,
    RobotStateError,
    SerialServoDriver,
    VideoCaptureCamera,
    VirtualClock,
    VisionError,
    calibrate_camera,
    collect_board_views,
    parse_world,
)

from .test_device_emulators import WORLD_TEXT, EmulatorProcess

WORLD = parse_world(WORLD_TEXT, name="test")
FAST = PhysicalSettings(move_ms=100.0, reset_ms=300.0)
DRIVERS: dict[str, type[SerialServoDriver]] = {"ssc32": SSC32, "maestro": Maestro}


@pytest.fixture(scope="module")
def world_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("worlds") / "test.world"
    path.write_text(WORLD_TEXT)
    return path


@pytest.fixture(scope="module")
def ssc32(world_file: Path) -> Iterator[EmulatorProcess]:
    emulator = EmulatorProcess("ssc32", world_file, "--seed", "11")
    yield emulator
    emulator.close()


@pytest.fixture(scope="module")
def calibration(ssc32: EmulatorProcess) -> CameraCalibration:
    """Made the way a user makes it: chessboard views from the calibration stream."""
    camera = VideoCaptureCamera(ssc32.info["calibration"])
    try:
        frames = collect_board_views(camera.read, views=16, max_frames=60)
    finally:
        camera.close()
    return calibrate_camera(frames)


def arm_on(emulator: EmulatorProcess, device: str, calibration: CameraCalibration,
           settings: PhysicalSettings = FAST) -> PhysicalArm:
    driver = DRIVERS[device](emulator.info["serial"])
    camera = VideoCaptureCamera(emulator.info["camera"])
    return PhysicalArm(WORLD, driver, camera, calibration, robot_id=f"{device}-test",
                       settings=settings)


def point_errors(points: object, reference: object) -> np.ndarray:
    return np.hypot(*(np.array(points) - np.array(reference)).T)


def test_calibration_from_the_stream(calibration: CameraCalibration) -> None:
    assert calibration.views >= 12
    assert calibration.rms_px < 0.3
    assert calibration.matrix[0, 0] == pytest.approx(0.95 * 320, rel=0.01)


@pytest.mark.parametrize("device", ["ssc32", "maestro"])
def test_reaches_a_configuration_and_observes_it(
        device: str, world_file: Path, calibration: CameraCalibration) -> None:
    emulator = EmulatorProcess(device, world_file, "--seed", "12")
    try:
        arm = arm_on(emulator, device, calibration)
        try:
            start = arm.reset()
            assert start.config == WORLD.start and not start.hit
            target = (32, 28, 31)
            obs = arm.move_to(target)
            truth = emulator.truth()
            ideal = ArmGeometry(WORLD).observe(target)
            assert obs.config == target and arm.config == target and not obs.hit
            assert truth["config"] == list(target)
            assert point_errors(obs.points, truth["points"]).max() < 1.5
            assert point_errors(obs.points, ideal.points).max() < 12.0  # servo and link errors
            assert obs.distance == pytest.approx(ideal.distance, abs=12.0)
            info = arm.describe()
            assert info.physical and info.calibration.startswith(calibration.calibration_class)
        finally:
            arm.close()
    finally:
        emulator.close()


def test_a_hit_seen_by_vision_moves_the_arm_back(ssc32: EmulatorProcess,
                                                 calibration: CameraCalibration) -> None:
    arm = arm_on(ssc32, "ssc32", calibration)
    try:
        arm.reset()
        before = arm.move_to((31, 30, 30))
        obs = arm.move_to((17, 30, 30))  # the elbow over the left obstacle
        assert obs.hit and obs.config == (17, 30, 30)
        assert arm.config == (31, 30, 30)
        assert ssc32.truth()["config"] == [31, 30, 30]
        again = arm.sense()
        assert point_errors(again.points, before.points).max() < 2.0
    finally:
        arm.close()


def test_port_vanishing_mid_move_raises_and_tries_to_stop(
        world_file: Path, calibration: CameraCalibration) -> None:
    emulator = EmulatorProcess("ssc32", world_file)
    try:
        arm = arm_on(emulator, "ssc32", calibration, PhysicalSettings(move_ms=3000.0,
                                                                      reset_ms=300.0))
        arm.reset()
        unplug = threading.Timer(0.5, os.kill, (emulator.proc.pid, signal.SIGKILL))
        unplug.start()
        try:
            with pytest.raises(RobotIOError, match="stopping the servos was attempted") as caught:
                arm.move_to((40, 30, 30))
        finally:
            unplug.cancel()
        assert "Reconnect the controller" in str(caught.value)
        assert arm.driver.stop_attempts >= 1
        assert arm.driver.last_stop_error is not None  # the port was gone, and so said
        with pytest.raises(RobotStateError, match="reset"):
            arm.sense()
        arm.close()
    finally:
        emulator.close()


class BlackCamera(CameraSource):
    def __init__(self) -> None:
        self.reads = 0

    def read(self) -> np.ndarray:
        self.reads += 1
        return np.zeros((240, 320, 3), np.uint8)


def test_frames_without_marks_are_retried_then_refused() -> None:
    camera = BlackCamera()
    settings = PhysicalSettings(move_ms=0.0, reset_ms=0.0, settle_s=0.0, vision_retries=2)
    arm = PhysicalArm(WORLD, SSC32(dry=True), camera, CameraCalibration.identity(320, 240),
                      settings=settings, clock=VirtualClock())
    with pytest.raises(VisionError, match="in 3 frames"):
        arm.reset()
    assert camera.reads == 3


class InterruptedSSC32(SSC32):
    def moving(self) -> bool:
        raise KeyboardInterrupt


def test_any_failure_during_a_move_stops_the_servos() -> None:
    driver = InterruptedSSC32(dry=True)
    arm = PhysicalArm(WORLD, driver, BlackCamera(), CameraCalibration.identity(320, 240),
                      clock=VirtualClock())
    with pytest.raises(KeyboardInterrupt):
        arm.reset()
    assert driver.stop_attempts == 1
    assert driver.history[-1] == b"STOP 0\rSTOP 1\rSTOP 2\r"


def test_calls_out_of_order_say_what_to_do() -> None:
    arm = PhysicalArm(WORLD, SSC32(dry=True), BlackCamera(), CameraCalibration.identity(320, 240))
    with pytest.raises(RobotStateError, match="reset"):
        arm.move_to((30, 30, 30))
    arm.close()
    with pytest.raises(RobotStateError, match="closed"):
        arm.reset()


def test_a_camera_that_is_not_there() -> None:
    with pytest.raises(RobotIOError, match="cannot open camera"):
        VideoCaptureCamera("http://127.0.0.1:9/none.mjpg", open_timeout_s=2.0)
