"""The physical arm: a servo controller, a camera, and the vision between them.

:class:`PhysicalArm` moves by a group move (one duration for all joints), waits until the
controller reports the motion done, lets the arm settle, grabs a fresh frame and measures it.
A frame in which the marks are not found is retried ``vision_retries`` times. When vision sees a
hit (a link over an obstacle, a mark off the image) the arm moves back where it was, as the
robot interface requires. Any failure during a move stops the servos first; a serial port that
fails or vanishes raises :class:`RobotIOError` saying so, and the arm must be reset afterwards.

Cameras are :class:`CameraSource` objects; :class:`VideoCaptureCamera` reads a device index or
a stream URL with ``cv2.VideoCapture`` on a thread, so that a read returns a frame exposed after
the call rather than one waiting in a buffer.
"""

from __future__ import annotations

import logging
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np

from ._arm import ArmObservation, Config
from ._calibration import CameraCalibration
from ._errors import RobotIOError, RobotStateError, VisionError
from ._robot import ArmRobot, MotorCommand, RobotInfo
from ._serial_base import ServoDriver
from ._vision import ArmVision, Scene, VisionConfig, VisionReading
from ._world import POSITIONS_PER_JOINT, World

__all__ = [
    "CameraSource",
    "Clock",
    "PhysicalArm",
    "PhysicalSettings",
    "RealClock",
    "VideoCaptureCamera",
    "VirtualClock",
]

log = logging.getLogger(__name__)
T = TypeVar("T")


class Clock(Protocol):
    """Time as a robot spends it."""

    def now(self) -> float:
        """Seconds on a monotonic clock."""

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass."""


class RealClock:
    """Wall time (``time.monotonic``, ``time.sleep``)."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class VirtualClock:
    """Robot time that passes only when slept through: an emulated move costs no wall time."""

    def __init__(self, start: float = 0.0) -> None:
        self._now = start
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._now

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            with self._lock:
                self._now += seconds


class CameraSource(ABC):
    """Where frames come from."""

    @abstractmethod
    def read(self) -> np.ndarray:
        """A frame (BGR or grey, uint8) whose exposure began after this call."""

    def close(self) -> None:  # noqa: B027 - sources without a device have nothing to release
        """Release the device."""


class VideoCaptureCamera(CameraSource):
    """A camera device index or stream URL read by ``cv2.VideoCapture`` on a thread."""

    def __init__(self, source: int | str, *, open_timeout_s: float = 10.0,
                 frame_timeout_s: float = 5.0, skip_frames: int = 1) -> None:
        import cv2

        self.source = source
        self.frame_timeout_s = frame_timeout_s
        self.skip_frames = skip_frames
        self._capture = cv2.VideoCapture(source)
        if not self._capture.isOpened():
            raise RobotIOError(f"cannot open camera {source!r} with cv2.VideoCapture: check the "
                               "device index or URL and that the camera or emulator is running")
        self._frame: np.ndarray | None = None
        self._count = 0
        self._failed = 0
        self._closing = threading.Event()
        self._ready = threading.Condition()
        self._thread = threading.Thread(target=self._pump, name=f"camera {source}", daemon=True)
        self._thread.start()
        self._wait_for(1, open_timeout_s)

    def _pump(self) -> None:
        while not self._closing.is_set():
            ok, frame = self._capture.read()
            with self._ready:
                if ok:
                    self._frame, self._count, self._failed = frame, self._count + 1, 0
                else:
                    self._failed += 1
                self._ready.notify_all()
            if not ok:
                self._closing.wait(0.05)

    def _wait_for(self, count: int, timeout_s: float) -> np.ndarray:
        deadline = time.monotonic() + timeout_s
        with self._ready:
            while self._count < count or self._frame is None:
                left = deadline - time.monotonic()
                if left <= 0 or self._closing.is_set():
                    raise RobotIOError(f"camera {self.source!r}: no frame within {timeout_s} s "
                                       f"({self._failed} failed reads); is the camera or stream "
                                       "still there?")
                self._ready.wait(left)
            return self._frame

    def read(self) -> np.ndarray:
        # The next frame may have been exposed before the call; skip that many.
        with self._ready:
            wanted = self._count + 1 + self.skip_frames
        return self._wait_for(wanted, self.frame_timeout_s).copy()

    def close(self) -> None:
        self._closing.set()
        self._thread.join(timeout=self.frame_timeout_s)
        self._capture.release()


@dataclass(frozen=True)
class PhysicalSettings:
    """How the physical arm moves and looks."""

    move_ms: float = 1000.0
    """Duration of one move, ms (longer when the joints' rate limits need it)."""
    reset_ms: float = 2000.0
    """Duration of the move to the start configuration, ms."""
    settle_s: float = 0.05
    """Wait after the controller reports the motion done, before the frame, s."""
    poll_s: float = 0.02
    """Interval between motion-done queries, s."""
    motion_timeout_s: float = 3.0
    """How long past a move's duration the controller may still report motion, s."""
    vision_retries: int = 3
    """Further frames tried when the marks are not found in one."""


class PhysicalArm(ArmRobot):
    """A real (or emulated) 3-DOF arm behind the robot interface."""

    def __init__(self, world: World, driver: ServoDriver, camera: CameraSource,
                 calibration: CameraCalibration, *, robot_id: str = "arm-0",
                 settings: PhysicalSettings | None = None, clock: Clock | None = None,
                 vision: VisionConfig | None = None) -> None:
        self.world = world
        self.driver = driver
        self.camera = camera
        self.calibration = calibration
        self.robot_id = robot_id
        self.settings = settings or PhysicalSettings()
        self.clock: Clock = clock or RealClock()
        self.vision = ArmVision(world, calibration, vision)
        self.robot_seconds = 0.0
        """Clock time spent moving and looking, s."""
        self.moves = 0
        """Physical moves made (a move back after a hit counts)."""
        self.last_reading: VisionReading | None = None
        """The full vision result of the most recent observation."""
        self._config: Config | None = None
        self._closed = False

    def describe(self) -> RobotInfo:
        servo = self.driver.servo_map.fingerprint()
        return RobotInfo(robot_id=self.robot_id, model="arm3", physical=True, dof=3,
                         positions=POSITIONS_PER_JOINT, world=self.world.name,
                         calibration=f"{self.calibration.calibration_class}-servo{servo}")

    @property
    def config(self) -> Config:
        if self._config is None:
            raise RobotStateError("the arm's position is unknown: call reset() first")
        return self._config

    @property
    def scene(self) -> Scene | None:
        """Target and obstacles found at the last reset."""
        return self.vision.scene

    def reset(self) -> ArmObservation:
        self._require_open()
        start = self.world.start
        self._config = None
        self._move(start, self.settings.reset_ms)
        began = self.clock.now()
        self._retry(lambda frame: self.vision.survey(frame, start), "survey the scene")
        obs = self._observe(start)
        self.robot_seconds += self.clock.now() - began
        self._config = start
        return obs

    def sense(self) -> ArmObservation:
        self._require_open()
        began = self.clock.now()
        obs = self._observe(self.config)
        self.robot_seconds += self.clock.now() - began
        return obs

    def apply(self, command: MotorCommand) -> ArmObservation:
        if command.joint not in (0, 1, 2) or command.delta not in (-1, 1):
            raise ValueError(f"bad motor command {command}: joint 0..2, delta +1 or -1")
        target = list(self.config)
        target[command.joint] += command.delta
        if not 0 <= target[command.joint] < POSITIONS_PER_JOINT:
            return self.sense()
        return self.move_to((target[0], target[1], target[2]))

    def move_to(self, config: Config) -> ArmObservation:
        self._require_open()
        here = self.config
        target = _checked(config)
        began = self.clock.now()
        self._move(target, self.settings.move_ms)
        obs = self._observe(target)
        if obs.hit:
            self._move(here, self.settings.move_ms)
        else:
            self._config = target
        self.robot_seconds += self.clock.now() - began
        return obs

    def stop(self) -> None:
        self.driver.stop()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.driver.stop()
        finally:
            self.driver.close()
            self.camera.close()

    # -- internals --------------------------------------------------------------------------

    def _require_open(self) -> None:
        if self._closed:
            raise RobotStateError("the arm is closed: make a new PhysicalArm")

    def _move(self, config: Config, duration_ms: float) -> None:
        """Group move and wait for it; any failure stops the servos before it propagates."""
        try:
            seconds = self.driver.move(config, duration_ms / 1000.0)
            self.moves += 1
            self._wait_motion(seconds)
        except RobotIOError as exc:
            self.driver.stop()
            self._config = None
            raise RobotIOError(self._lost_message(config, exc)) from exc
        except BaseException:
            self.driver.stop()
            self._config = None
            raise
        self.clock.sleep(self.settings.settle_s)

    def _wait_motion(self, seconds: float) -> None:
        # Polled from the start, so that a controller lost mid-move is noticed at once.
        clock = self.clock
        deadline = clock.now() + seconds + self.settings.motion_timeout_s
        clock.sleep(min(seconds, self.settings.poll_s))
        while self.driver.moving():
            if clock.now() > deadline:
                raise RobotIOError(f"{self.driver.name} still reports motion "
                                   f"{self.settings.motion_timeout_s} s after the move should "
                                   "have ended: check the servos' power and the controller")
            clock.sleep(self.settings.poll_s)

    def _lost_message(self, config: Config, exc: RobotIOError) -> str:
        stop = self.driver.last_stop_error
        stopped = ("the servos were told to stop" if stop is None
                   else f"stopping the servos was attempted and failed ({stop.__cause__ or stop})")
        return (f"the move to {config} failed: {exc}; {stopped}. Reconnect the controller "
                "and check its power, then start the agent again (or, from Python, reset() "
                "the arm)")

    def _observe(self, config: Config) -> ArmObservation:
        reading = self._retry(lambda frame: self.vision.read(frame, config), "find the arm")
        self.last_reading = reading
        return reading.observation()

    def _retry(self, measure: Callable[[np.ndarray], T], what: str) -> T:
        attempts = 1 + self.settings.vision_retries
        last: VisionError | None = None
        for attempt in range(attempts):
            frame = self.camera.read()
            try:
                return measure(frame)
            except VisionError as exc:
                last = exc
                log.debug("vision: %s failed on frame %d: %s", what, attempt + 1, exc)
        raise VisionError(f"could not {what} in {attempts} frames: {last}. Check the camera's "
                          "view, focus and light") from last


def _checked(config: Config) -> Config:
    if len(config) != 3 or not all(isinstance(p, int | np.integer) and
                                   0 <= p < POSITIONS_PER_JOINT for p in config):
        raise ValueError(f"a configuration is three servo positions 0..{POSITIONS_PER_JOINT - 1},"
                         f" got {config!r}")
    return (int(config[0]), int(config[1]), int(config[2]))
