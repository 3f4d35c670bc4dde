"""The hardware side of a robot agent: one physical arm assembled from a port and a camera.

``evofleet agent`` drives one arm: a servo controller on a serial port, held exclusively (a
second agent on the same port is refused), a camera read with ``cv2.VideoCapture``, and the
camera's calibration, made from a chessboard stream or loaded from a file. :class:`AgentArm` is
the :class:`PhysicalArm` it hands its worker: it counts the frames its vision could not read,
and :meth:`AgentArm.halt` stops the servos at once and refuses every later motion, so that a
signal ends a job between two moves instead of at its end.

Calibration for real hardware: print a chessboard of 9 x 6 inner corners (10 x 7 squares) flat
on card, then give ``--calibrate-from`` the camera itself and move the board through a dozen
poses over the whole image, tilted up to about 30 degrees, while a frame is read every half
second until 14 views of the board are kept; ``--calibration FILE`` saves the result, and loads
it next time.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from ._calibration import CameraCalibration, calibrate_camera, collect_board_views
from ._errors import CalibrationError, RobotHalted, VisionError
from ._maestro import Maestro
from ._physical import CameraSource, Clock, PhysicalArm, PhysicalSettings, VideoCaptureCamera
from ._serial_base import SerialServoDriver, ServoDriver
from ._servo_map import ServoMap
from ._ssc32 import SSC32
from ._world import World

__all__ = [
    "AGENT_DRIVERS",
    "AgentArm",
    "calibrate_from",
    "camera_source",
    "load_or_calibrate",
    "load_servo_map",
    "open_driver",
    "same_workspace",
]

log = logging.getLogger(__name__)
T = TypeVar("T")

AGENT_DRIVERS: dict[str, type[SerialServoDriver]] = {"ssc32": SSC32, "maestro": Maestro}
"""Servo controllers an agent can drive, by the name ``--driver`` takes."""


def camera_source(text: str) -> int | str:
    """A ``--camera`` value: a device index (``0``) or a stream URL / file path."""
    return int(text) if text.strip().isdigit() else text


def open_driver(kind: str, port: str, servo_map: ServoMap | None = None, *,
                baudrate: int | None = None) -> SerialServoDriver:
    """The controller ``kind`` on ``port``, locked so that no other agent can drive it."""
    try:
        driver_class = AGENT_DRIVERS[kind]
    except KeyError:
        raise ValueError(f"unknown driver {kind!r}: choose {', '.join(AGENT_DRIVERS)}") from None
    return driver_class(port, servo_map, baudrate=baudrate, exclusive=True)


def load_servo_map(path: str | Path) -> ServoMap:
    """A servo map saved as JSON (:meth:`ServoMap.to_dict`)."""
    try:
        return ServoMap.from_dict(json.loads(Path(path).read_text()))
    except (OSError, ValueError, AttributeError) as exc:
        raise CalibrationError(f"cannot read the servo map {path}: {exc}; write it as "
                               '{"joints": [{"channel": 0, "pulses_us": [60 widths], "min_us": '
                               '500, "max_us": 2500, "max_rate_us_per_s": 2000}, ...]}') from exc


def calibrate_from(source: int | str, *, views: int = 14, max_frames: int = 240,
                   interval_s: float = 0.5) -> CameraCalibration:
    """Calibrate from the chessboard shown on camera or stream ``source``, one frame every
    ``interval_s`` (time for a hand to move the board to another pose)."""
    camera = VideoCaptureCamera(source)

    def paced() -> np.ndarray:
        time.sleep(interval_s)
        return camera.read()

    try:
        frames = collect_board_views(paced if interval_s > 0 else camera.read, views=views,
                                     max_frames=max_frames)
    finally:
        camera.close()
    return calibrate_camera(frames)


def load_or_calibrate(calibration_file: Path | None, source: int | str | None, *,
                      interval_s: float = 0.5) -> CameraCalibration:
    """Calibrate from ``source`` (saving to ``calibration_file`` when given), else load
    ``calibration_file``."""
    if source is not None:
        calibration = calibrate_from(source, interval_s=interval_s)
        log.info("camera calibrated from %s: %d views, rms %.3f px", source, calibration.views,
                 calibration.rms_px)
        if calibration_file is not None:
            calibration.save(calibration_file)
        return calibration
    if calibration_file is None:
        raise CalibrationError("the camera needs a calibration: give --calibration FILE (saved "
                               "before) or --calibrate-from CAMERA|URL showing a chessboard")
    if not calibration_file.exists():
        raise CalibrationError(f"no calibration file {calibration_file}: make one with "
                               "--calibrate-from CAMERA|URL --calibration FILE")
    return CameraCalibration.load(calibration_file)


def same_workspace(a: World, b: World) -> bool:
    """True when two worlds describe the same arm, scene and start (names aside)."""
    def shape(w: World) -> tuple[object, ...]:
        return (w.width, w.height, w.base, w.links, w.target, w.obstacles, w.start)

    return shape(a) == shape(b)


class AgentArm(PhysicalArm):
    """The agent's physical arm: counts unreadable frames and can be halted from a signal."""

    def __init__(self, world: World, driver: ServoDriver, camera: CameraSource,
                 calibration: CameraCalibration, *, robot_id: str = "arm-0",
                 settings: PhysicalSettings | None = None, clock: Clock | None = None) -> None:
        super().__init__(world, driver, camera, calibration, robot_id=robot_id,
                         settings=settings, clock=clock)
        self.invalid_frames = 0
        """Frames in which the vision could not find the arm (each one retried)."""
        self.halted: str | None = None
        """Why :meth:`halt` was called, or None."""

    def halt(self, reason: str) -> None:
        """Stop the servos now; every later motion raises :class:`RobotHalted`."""
        self.halted = reason
        self.stop()

    def cancel(self, reason: str) -> None:
        """Refuse every later motion (:class:`RobotHalted`); the move under way ends first.
        Safe from any thread: nothing is sent to the controller here."""
        self.halted = reason

    def _require_open(self) -> None:
        super()._require_open()
        if self.halted is not None:
            raise RobotHalted(f"arm {self.robot_id} was halted ({self.halted}): the servos "
                              "were told to stop")

    def _retry(self, measure: Callable[[np.ndarray], T], what: str) -> T:
        def counted(frame: np.ndarray) -> T:
            try:
                return measure(frame)
            except VisionError:
                self.invalid_frames += 1
                raise

        return super()._retry(counted, what)
