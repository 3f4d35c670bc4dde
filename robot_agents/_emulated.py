"""The emulated physical arm: servos, true geometry and a camera, with the seed's difficulties.

Ground truth is the pymunk :class:`ArmGeometry` over the world with each link length drawn off
nominal. The servos follow the pulse widths of a :class:`ServoBank` (what a controller outputs),
and every joint lands off its commanded angle by

* a fixed zero offset per joint (the servos are not calibrated),
* a jitter redrawn at every new target,
* half the backlash, short of the target on the side it came from.

The camera sees the arm from above as the seed's did (section 2): a light background lit
unevenly (a gradient, a reflection, vignetting), a white target disc, black obstacles, grey links
and one black mark on each pivot (shoulder, elbow, wrist, end effector). Each mark is a black disc
on a white round washer, so that it stays separable from a black obstacle it passes over. Frames
are drawn at ``supersample`` times the resolution, pushed through the lens (radial distortion
k1, k2 applied with ``cv2.remap``), averaged down to the image size, lit, and given sensor noise;
mark centres are displaced by the centroid noise in each frame. The same lens shows a chessboard
at several poses (:meth:`EmulatedRig.calibration_frame`) for the camera calibration.

:class:`NoiseModel` holds the magnitude of every source; ``NoiseModel().scaled(level)`` scales
them all (0 = the ideal arm and camera). Randomness comes from one seed, split into independent
streams for the fixed errors, the motions and the frames, so that the arm's true motion does not
depend on how many frames were looked at.
"""

from __future__ import annotations

import itertools
import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace

import cv2
import numpy as np

from ._arm import LINK_RADIUS, ArmGeometry, ArmObservation, Config
from ._calibration import BOARD_PATTERN, CameraCalibration, calibrate_camera
from ._physical import CameraSource, Clock, PhysicalArm, PhysicalSettings, RealClock, VirtualClock
from ._serial_base import ServoDriver
from ._servo_map import CENTER_US, US_PER_POSITION, ServoMap
from ._world import POSITIONS_PER_JOINT, STEP_DEGREES, World

__all__ = [
    "BOARD_PATTERN",
    "MARK_RADIUS_PX",
    "PLATE_RADIUS_PX",
    "CameraModel",
    "EmulatedArm",
    "EmulatedRig",
    "NoiseModel",
    "RigCamera",
    "RigDriver",
    "ServoBank",
]

MARK_RADIUS_PX = 4.0
"""Radius of a black joint mark, px."""
PLATE_RADIUS_PX = 7.0
"""Radius of the white washer under each mark, px."""

# Reflectances (0 black .. 1 white) and the exposure that turns lit reflectance into grey levels.
_BACKGROUND = 0.70
_TARGET = 1.0
_OBSTACLE = 0.07
_LINK = 0.45
_PLATE = 1.0
_MARK = 0.05
_BOARD_DARK = 0.06
_EXPOSURE = 190.0
_SHIFT = 4  # fractional bits of cv2 drawing coordinates


@dataclass(frozen=True)
class NoiseModel:
    """Magnitudes of the real-world difficulties at noise level 1.

    The seed names these difficulties but gives no numbers; at level 1 each one moves the
    measured marks by a few pixels, as the seed's photographs suggest, without defeating the
    vision."""

    servo_offset_deg: float = 1.5
    """Standard deviation of each joint's fixed zero error, degrees."""
    servo_jitter_deg: float = 0.4
    """Standard deviation of the error redrawn at every new servo target, degrees."""
    backlash_deg: float = 1.0
    """Dead band of each joint: it stops half of this short of the target, degrees."""
    link_error_px: float = 1.5
    """Standard deviation of each link's length off nominal, px."""
    k1: float = -0.25
    """Radial lens distortion, coefficient of r^2 (normalized image coordinates; < 0 barrel)."""
    k2: float = 0.06
    """Radial lens distortion, coefficient of r^4."""
    centroid_noise_px: float = 0.3
    """Standard deviation of each mark's displacement in one frame, px."""
    pixel_noise: float = 2.0
    """Standard deviation of the sensor noise, grey levels (of 255)."""
    light_gradient: float = 0.12
    """Brightness change across the image along the light's direction, fraction."""
    light_spot: float = 0.25
    """Extra brightness at the centre of the reflection, fraction."""
    vignetting: float = 0.15
    """Brightness lost in the image corners, fraction."""

    def scaled(self, level: float) -> NoiseModel:
        """Every source multiplied by ``level`` (0 = ideal, 1 = these magnitudes)."""
        if not (math.isfinite(level) and level >= 0):
            raise ValueError(f"noise level must be a finite number >= 0, got {level}")
        return replace(self, **{f.name: getattr(self, f.name) * level for f in fields(self)})

    @classmethod
    def ideal(cls) -> NoiseModel:
        """No noise at all: the emulated rig then sees what the ideal model computes."""
        return cls().scaled(0.0)


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera with radial distortion whose ideal image is the world's pixel grid."""

    width: int
    """Image width, px."""
    height: int
    """Image height, px."""
    focal_px: float
    """Focal length, px."""
    k1: float = 0.0
    """Radial distortion, r^2 coefficient."""
    k2: float = 0.0
    """Radial distortion, r^4 coefficient."""

    @classmethod
    def for_world(cls, world: World, noise: NoiseModel) -> CameraModel:
        """The rig's camera: focal length 0.95 image widths (about 55 degrees across)."""
        return cls(world.width, world.height, 0.95 * world.width, noise.k1, noise.k2)

    @property
    def center(self) -> tuple[float, float]:
        """Principal point, px (the image centre)."""
        return (self.width - 1) / 2.0, (self.height - 1) / 2.0

    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        cx, cy = self.center
        return np.array([[self.focal_px, 0.0, cx], [0.0, self.focal_px, cy], [0.0, 0.0, 1.0]])

    def distort(self, points: np.ndarray) -> np.ndarray:
        """Ideal image points (N, 2) -> where the lens puts them, px."""
        cx, cy = self.center
        x = (points[:, 0] - cx) / self.focal_px
        y = (points[:, 1] - cy) / self.focal_px
        r2 = x * x + y * y
        scale = 1.0 + self.k1 * r2 + self.k2 * r2 * r2
        return np.stack([x * scale * self.focal_px + cx, y * scale * self.focal_px + cy], axis=1)

    def undistort(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Frame points (N, 2) -> ideal points and a mask of those the lens can image at all."""
        cx, cy = self.center
        x = (points[:, 0] - cx) / self.focal_px
        y = (points[:, 1] - cy) / self.focal_px
        rd = np.hypot(x, y)
        if len(rd) > 4096:  # many points: solve on a table of radii and interpolate
            table = np.linspace(0.0, float(rd.max()) + 1e-9, 4096)
            solved, ok = self._undistort_radius(table)
            r = np.interp(rd, table, solved)
            valid = np.interp(rd, table, ok.astype(np.float64)) > 0.999
        else:
            r, valid = self._undistort_radius(rd)
        ratio = np.where(rd > 1e-12, r / np.where(rd > 1e-12, rd, 1.0), 1.0)
        ideal = np.stack([x * ratio * self.focal_px + cx, y * ratio * self.focal_px + cy], axis=1)
        return ideal, valid

    def _undistort_radius(self, rd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Solve r (1 + k1 r^2 + k2 r^4) = rd by Newton; also says where a solution exists."""
        r = rd.copy()
        for _ in range(30):
            r2 = r * r
            f = r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2) - rd
            df = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2
            r = r - f / np.where(np.abs(df) < 1e-9, 1e-9, df)
        r2 = r * r
        residual = np.abs(r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2) - rd)
        slope = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2
        return r, (residual < 1e-7) & (slope > 0) & (r >= 0)


class ServoBank:
    """The pulse outputs of a servo controller: one linear ramp per channel (0 us = off)."""

    def __init__(self, channels: int, clock: Clock,
                 on_target: Callable[[int, float, float], None] | None = None,
                 lock: threading.RLock | None = None) -> None:
        self.channels = channels
        self.clock = clock
        self._on_target = on_target
        self._ramps = [(0.0, 0.0, 0.0, 0.0)] * channels  # start us, end us, t0, t1
        # The rig shares its lock with the bank, so that a frame sees one consistent state.
        self._lock = lock or threading.RLock()

    def _check(self, channel: int) -> None:
        if not 0 <= channel < self.channels:
            raise ValueError(f"channel {channel} outside 0..{self.channels - 1}")

    def set_target(self, channel: int, pulse_us: float, seconds: float = 0.0) -> None:
        """Ramp ``channel`` from where it is to ``pulse_us`` over ``seconds`` (0 = at once)."""
        self._check(channel)
        with self._lock:
            now = self.clock.now()
            here = self.pulse(channel)
            if self._on_target is not None:
                self._on_target(channel, here, pulse_us)
            if pulse_us == 0 or here == 0 or seconds <= 0:
                self._ramps[channel] = (pulse_us, pulse_us, now, now)
            else:
                self._ramps[channel] = (here, pulse_us, now, now + seconds)

    def stop(self, channel: int) -> None:
        """Freeze ``channel`` at the pulse width it outputs now."""
        self._check(channel)
        with self._lock:
            here = self.pulse(channel)
            now = self.clock.now()
            self._ramps[channel] = (here, here, now, now)

    def pulse(self, channel: int) -> float:
        """Pulse width ``channel`` outputs now, us."""
        with self._lock:
            start, end, t0, t1 = self._ramps[channel]
            now = self.clock.now()
            if now >= t1 or t1 <= t0:
                return end
            return start + (end - start) * (now - t0) / (t1 - t0)

    def target(self, channel: int) -> float:
        """Where ``channel`` is heading, us."""
        with self._lock:
            return self._ramps[channel][1]

    def ramp_end(self, channel: int) -> float:
        """Clock time at which ``channel`` arrives."""
        with self._lock:
            return self._ramps[channel][3]

    def moving(self, channels: Sequence[int] | None = None) -> bool:
        """True while one of ``channels`` (default all) still ramps."""
        now = self.clock.now()
        with self._lock:
            chosen = range(self.channels) if channels is None else channels
            return any(self._ramps[c][3] > now for c in chosen)


class EmulatedRig:
    """The emulated arm and camera: driven by pulse widths, observed through camera frames."""

    def __init__(self, world: World, noise: NoiseModel | None = None, seed: int = 0,
                 clock: Clock | None = None, *, channels: Sequence[int] = (0, 1, 2),
                 bank_channels: int = 32, supersample: int = 4) -> None:
        self.world = world
        self.noise = noise if noise is not None else NoiseModel()
        self.clock = clock if clock is not None else RealClock()
        self.channels = tuple(channels)
        fixed, motion, frames = (np.random.default_rng(s)
                                 for s in np.random.SeedSequence(seed).spawn(3))
        self._motion_rng, self._frame_rng = motion, frames
        links = tuple(max(1.0, length + fixed.normal(0.0, self.noise.link_error_px))
                      for length in world.links)
        self.truth_world = replace(world, links=(links[0], links[1], links[2]))
        self.geometry = ArmGeometry(self.truth_world)
        self.camera = CameraModel.for_world(world, self.noise)
        self._offset_deg = fixed.normal(0.0, self.noise.servo_offset_deg, len(self.channels))
        self._jitter_deg = np.zeros(len(self.channels))
        self._direction = np.zeros(len(self.channels))
        self._rest = np.array(world.start, dtype=float)
        self._renderer = SceneRenderer(world, self.camera, supersample)
        self._light = _illumination(world.width, world.height, self.noise, fixed)
        self._poses = board_poses(self.camera)
        self._lock = threading.RLock()
        self.bank = ServoBank(bank_channels, self.clock, on_target=self._on_target,
                              lock=self._lock)

    def reseed(self, seed: int) -> None:
        """Draw the motion and frame noise from ``seed`` from now on, keeping the fixed errors
        (link lengths, servo offsets, light): the same arm on another run."""
        motion, frames = (np.random.default_rng(s)
                          for s in np.random.SeedSequence([seed, 0x5EED]).spawn(2))
        with self._lock:
            self._motion_rng, self._frame_rng = motion, frames

    # -- the servos -------------------------------------------------------------------------

    def _on_target(self, channel: int, here_us: float, target_us: float) -> None:
        if channel not in self.channels:
            return
        joint = self.channels.index(channel)
        with self._lock:
            if target_us == 0:  # pulses off: the joint stays where it physically is
                self._rest[joint] = self._joint_position(joint, here_us)
                return
            start = here_us if here_us else _position_of(self._rest[joint])
            if target_us != start:
                self._direction[joint] = math.copysign(1.0, target_us - start)
            self._jitter_deg[joint] = self._motion_rng.normal(0.0, self.noise.servo_jitter_deg)

    def _joint_position(self, joint: int, pulse_us: float) -> float:
        if pulse_us == 0:
            return float(self._rest[joint])
        commanded = POSITIONS_PER_JOINT // 2 + (pulse_us - CENTER_US) / US_PER_POSITION
        error = (self._offset_deg[joint] + self._jitter_deg[joint]
                 - self._direction[joint] * self.noise.backlash_deg / 2.0)
        return float(commanded + error / STEP_DEGREES)

    def joint_positions(self) -> tuple[float, ...]:
        """True (fractional) servo positions of the joints now."""
        with self._lock:
            return tuple(self._joint_position(j, self.bank.pulse(c))
                         for j, c in enumerate(self.channels))

    def commanded(self) -> Config:
        """The configuration the controller's pulses stand for now (nearest positions)."""
        positions = []
        for channel in self.channels:
            pulse = self.bank.pulse(channel)
            p = POSITIONS_PER_JOINT // 2 + (pulse - CENTER_US) / US_PER_POSITION if pulse else 0
            positions.append(min(POSITIONS_PER_JOINT - 1, max(0, round(p))))
        return (positions[0], positions[1], positions[2])

    # -- ground truth and the camera --------------------------------------------------------

    def truth(self) -> ArmObservation:
        """What an ideal camera would see of the true arm now (the emulator's ground truth)."""
        with self._lock:
            marks = self.geometry.points(self.joint_positions())  # type: ignore[arg-type]
        tx, ty = self.world.target
        ex, ey = marks[-1]
        return ArmObservation(config=self.commanded(), points=marks,
                              hit=self.geometry.hits(marks), see=self.geometry.sees(marks[-1]),
                              distance=math.hypot(ex - tx, ey - ty))

    def frame(self) -> np.ndarray:
        """One camera frame of the arm now (BGR, uint8)."""
        with self._lock:
            true_marks = self.geometry.points(self.joint_positions())  # type: ignore[arg-type]
            marks: np.ndarray = np.array(true_marks)
            marks += self._frame_rng.normal(0.0, self.noise.centroid_noise_px, marks.shape)
            image = self._renderer.render_arm(marks)
            return self._expose(image)

    def calibration_frame(self, index: int) -> np.ndarray:
        """The chessboard shown at pose ``index`` (cycling over the poses), BGR uint8."""
        with self._lock:
            rvec, tvec = self._poses[index % len(self._poses)]
            return self._expose(self._renderer.render_board(rvec, tvec))

    def board_corners(self, index: int) -> np.ndarray:
        """Ideal image positions of the chessboard's inner corners at pose ``index``, px."""
        rvec, tvec = self._poses[index % len(self._poses)]
        projected, _ = cv2.projectPoints(board_object_points(), rvec, tvec,
                                         self.camera.matrix(), None)
        return projected.reshape(-1, 2)

    @property
    def calibration_views(self) -> int:
        """Number of distinct chessboard poses."""
        return len(self._poses)

    def _expose(self, reflectance: np.ndarray) -> np.ndarray:
        grey = reflectance * self._light
        grey *= _EXPOSURE
        if self.noise.pixel_noise > 0:
            noise = self._frame_rng.standard_normal(grey.shape, dtype=np.float32)
            noise *= self.noise.pixel_noise
            grey += noise
        out = np.clip(grey + 0.5, 0, 255).astype(np.uint8)
        return cv2.cvtColor(out, cv2.COLOR_GRAY2BGR)


def _position_of(position: float) -> float:
    """Nominal pulse width of a (fractional) servo position, us."""
    return CENTER_US + (position - POSITIONS_PER_JOINT // 2) * US_PER_POSITION


def _illumination(width: int, height: int, noise: NoiseModel,
                  rng: np.random.Generator) -> np.ndarray:
    """Multiplicative light field: a gradient, one reflection, vignetting (float32, HxW)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    angle = rng.uniform(0.0, 2.0 * math.pi)
    along = ((u - width / 2) * math.cos(angle) + (v - height / 2) * math.sin(angle))
    light = 1.0 + noise.light_gradient * along / max(width, height)
    sx, sy = rng.uniform(0.25, 0.75) * width, rng.uniform(0.25, 0.75) * height
    sigma = 0.35 * width
    light *= 1.0 + noise.light_spot * np.exp(-((u - sx) ** 2 + (v - sy) ** 2) / (2 * sigma**2))
    r2 = ((u - width / 2) ** 2 + (v - height / 2) ** 2) / ((width / 2) ** 2 + (height / 2) ** 2)
    light *= 1.0 - noise.vignetting * r2
    return light.astype(np.float32)


def board_object_points() -> np.ndarray:
    """The chessboard's inner corners on the board plane, in squares (z = 0), row by row."""
    cols, rows = BOARD_PATTERN
    grid = np.zeros((rows * cols, 3), np.float64)
    grid[:, 0] = np.tile(np.arange(cols), rows) - (cols - 1) / 2.0
    grid[:, 1] = np.repeat(np.arange(rows), cols) - (rows - 1) / 2.0
    return grid


def board_poses(camera: CameraModel) -> list[tuple[np.ndarray, np.ndarray]]:
    """Chessboard poses over the image: its centre, four sides, four corners, each tilted."""
    cols = BOARD_PATTERN[0] + 3  # squares across, with the white border
    width, height = camera.width, camera.height
    poses = []
    places = [(0.5, 0.5, 0, 0), (0.5, 0.5, 25, 0), (0.5, 0.5, 0, -25), (0.5, 0.5, -15, 20),
              (0.3, 0.3, 15, 15), (0.7, 0.3, 15, -15), (0.3, 0.7, -15, 15), (0.7, 0.7, -15, -15),
              (0.5, 0.3, 20, 0), (0.5, 0.7, -20, 0), (0.3, 0.5, 0, 20), (0.7, 0.5, 0, -20),
              (0.35, 0.4, 30, 10), (0.65, 0.6, -10, -30), (0.45, 0.55, 10, 30),
              (0.55, 0.45, -30, -10)]
    for i, (fx, fy, tilt_x, tilt_y) in enumerate(places):
        spin = math.radians(8.0 * ((i % 5) - 2))
        rotation = (cv2.Rodrigues(np.array([math.radians(tilt_x), 0.0, 0.0]))[0]
                    @ cv2.Rodrigues(np.array([0.0, math.radians(tilt_y), 0.0]))[0]
                    @ cv2.Rodrigues(np.array([0.0, 0.0, spin]))[0])
        span = 0.55 if (fx, fy) == (0.5, 0.5) else 0.45  # board width over image width
        z = camera.focal_px * cols / (span * width)
        cx, cy = camera.center
        u, v = fx * (width - 1), fy * (height - 1)
        tvec = np.array([(u - cx) / camera.focal_px * z, (v - cy) / camera.focal_px * z, z])
        poses.append((cv2.Rodrigues(rotation)[0], tvec))
    return poses


class SceneRenderer:
    """Draws the world supersampled and images it through the camera's lens."""

    def __init__(self, world: World, camera: CameraModel, supersample: int = 4) -> None:
        self.world = world
        self.camera = camera
        self.s = supersample
        self.margin = self._margin()
        w, h = world.width + 2 * self.margin, world.height + 2 * self.margin
        self.canvas_size = (w * supersample, h * supersample)
        self._map_x, self._map_y = self._lens_maps()
        self._static = self._draw_static()
        self._board = _board_texture()

    def _to_canvas(self, x: float, y: float) -> tuple[int, int]:
        s, m, one = self.s, self.margin, 1 << _SHIFT
        return (round(((x + m + 0.5) * s - 0.5) * one), round(((y + m + 0.5) * s - 0.5) * one))

    def _margin(self) -> int:
        w, h = self.camera.width, self.camera.height
        border = np.array([(x, y) for x in np.linspace(0, w - 1, 33) for y in (0, h - 1)]
                          + [(x, y) for y in np.linspace(0, h - 1, 25) for x in (0, w - 1)])
        ideal, valid = self.camera.undistort(border)
        if not valid.any():
            return 2
        ideal = ideal[valid]
        over = max(0.0, -ideal[:, 0].min(), ideal[:, 0].max() - (w - 1),
                   -ideal[:, 1].min(), ideal[:, 1].max() - (h - 1))
        return int(min(math.ceil(over) + 2, max(w, h) // 2))

    def _lens_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """For each supersampled frame pixel, where in the canvas the lens takes it from."""
        s, m, cam = self.s, self.margin, self.camera
        cx, cy = cam.center
        xs = (((np.arange(cam.width * s) + 0.5) / s - 0.5 - cx) / cam.focal_px)[None, :]
        ys = (((np.arange(cam.height * s) + 0.5) / s - 0.5 - cy) / cam.focal_px)[:, None]
        rd = np.hypot(xs, ys)
        table = np.linspace(0.0, float(rd.max()) + 1e-9, 4096)
        radius, ok = cam._undistort_radius(table)
        stretch = np.interp(rd, table, np.where(table > 0, radius / np.maximum(table, 1e-12), 1.0))
        valid = np.interp(rd, table, ok.astype(np.float64)) > 0.999
        map_x = ((xs * stretch * cam.focal_px + cx + m + 0.5) * s - 0.5).astype(np.float32)
        map_y = ((ys * stretch * cam.focal_px + cy + m + 0.5) * s - 0.5).astype(np.float32)
        map_x[~valid] = -10.0
        map_y[~valid] = -10.0
        # Fixed-point maps remap several times faster, at 1/32 canvas pixel.
        fixed_xy, fixed_frac = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        return fixed_xy, fixed_frac

    def _draw_static(self) -> np.ndarray:
        canvas = np.full((self.canvas_size[1], self.canvas_size[0]), _grey(_BACKGROUND), np.uint8)
        world = self.world
        for rect in world.obstacles:
            # cv2.fillPoly also fills the pixels its edges pass through: pull them in by half
            # a canvas pixel so that the drawn rectangle covers exactly its area.
            inset = 0.5 / self.s
            x0, y0, x1, y1 = rect.x0 + inset, rect.y0 + inset, rect.x1 - inset, rect.y1 - inset
            corners = [self._to_canvas(x, y) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
            cv2.fillPoly(canvas, [np.array(corners, np.int32)], _grey(_OBSTACLE), cv2.LINE_AA,
                         _SHIFT)
        self._circle(canvas, world.target, world.target_radius, _TARGET)
        return canvas

    def _circle(self, canvas: np.ndarray, centre: Sequence[float], radius: float,
                reflectance: float) -> None:
        radius_fixed = round(radius * self.s * (1 << _SHIFT))
        cv2.circle(canvas, self._to_canvas(centre[0], centre[1]), radius_fixed,
                   _grey(reflectance), -1, cv2.LINE_AA, _SHIFT)

    def render_arm(self, marks: np.ndarray) -> np.ndarray:
        """Reflectance image (float32, HxW) of the scene with the arm through ``marks``."""
        canvas = self._static.copy()
        thickness = round(2 * LINK_RADIUS * self.s)
        ends = [self._to_canvas(x, y) for x, y in marks]
        for a, b in itertools.pairwise(ends):
            cv2.line(canvas, a, b, _grey(_LINK), thickness, cv2.LINE_AA, _SHIFT)
        for mark in marks:
            self._circle(canvas, mark, PLATE_RADIUS_PX, _PLATE)
            self._circle(canvas, mark, MARK_RADIUS_PX, _MARK)
        return self._through_lens(canvas)

    def render_board(self, rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
        """Reflectance image of the chessboard at pose (rvec, tvec) over a plain background."""
        canvas = np.full((self.canvas_size[1], self.canvas_size[0]), _grey(_BACKGROUND), np.uint8)
        rotation = cv2.Rodrigues(rvec)[0]
        board_to_image = self.camera.matrix() @ np.column_stack(
            [rotation[:, 0], rotation[:, 1], tvec])
        s, m = self.s, self.margin
        image_to_canvas = np.array([[s, 0, (m + 0.5) * s - 0.5], [0, s, (m + 0.5) * s - 0.5],
                                    [0, 0, 1]])
        homography = image_to_canvas @ board_to_image @ _TEXTURE_TO_BOARD
        cv2.warpPerspective(self._board, homography, self.canvas_size, canvas,
                            cv2.INTER_LINEAR, cv2.BORDER_TRANSPARENT)
        return self._through_lens(canvas)

    def _through_lens(self, canvas: np.ndarray) -> np.ndarray:
        sharp = cv2.remap(canvas, self._map_x, self._map_y, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        small = cv2.resize(sharp, (self.camera.width, self.camera.height),
                           interpolation=cv2.INTER_AREA)
        return small.astype(np.float32) / 255.0


def _grey(reflectance: float) -> int:
    return round(reflectance * 255)


_TEXTURE_SQUARE = 48  # texture pixels per chessboard square


def _board_texture() -> np.ndarray:
    """The chessboard with a one-square white border, one byte per texture pixel."""
    cols, rows = BOARD_PATTERN[0] + 1, BOARD_PATTERN[1] + 1
    q = _TEXTURE_SQUARE
    texture = np.full(((rows + 2) * q, (cols + 2) * q), _grey(_TARGET), np.uint8)
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                texture[(r + 1) * q:(r + 2) * q, (c + 1) * q:(c + 2) * q] = _grey(_BOARD_DARK)
    return texture


def _texture_to_board() -> np.ndarray:
    """Texture pixel -> board plane coordinates (squares, centred on the inner corners)."""
    cols, rows = BOARD_PATTERN[0] + 3, BOARD_PATTERN[1] + 3
    q = _TEXTURE_SQUARE
    return np.array([[1 / q, 0, 0.5 / q - cols / 2], [0, 1 / q, 0.5 / q - rows / 2], [0, 0, 1]])


_TEXTURE_TO_BOARD = _texture_to_board()


class RigDriver(ServoDriver):
    """The emulated controller in-process: moves go straight to the rig's servo bank."""

    name = "emulated controller"

    def __init__(self, rig: EmulatedRig, servo_map: ServoMap | None = None) -> None:
        super().__init__(servo_map or ServoMap.default(rig.channels))
        self.rig = rig

    def _send_targets(self, pulses: Sequence[float], seconds: float,
                      start: Sequence[float] | None) -> None:
        for channel, pulse in zip(self.servo_map.channels, pulses, strict=True):
            self.rig.bank.set_target(channel, pulse, seconds)

    def moving(self) -> bool:
        return self.rig.bank.moving(self.servo_map.channels)

    def read_pulses(self) -> tuple[float, ...]:
        return tuple(self.rig.bank.pulse(c) for c in self.servo_map.channels)

    def _halt(self) -> None:
        for channel in self.servo_map.channels:
            self.rig.bank.stop(channel)


class RigCamera(CameraSource):
    """The rig's camera in-process: every read renders a fresh frame."""

    def __init__(self, rig: EmulatedRig, *, calibration_pattern: bool = False) -> None:
        self.rig = rig
        self.calibration_pattern = calibration_pattern
        self._shown = 0

    def read(self) -> np.ndarray:
        if self.calibration_pattern:
            self._shown += 1
            return self.rig.calibration_frame(self._shown - 1)
        return self.rig.frame()


class EmulatedArm(PhysicalArm):
    """The emulated rig behind the physical arm's own code path, without a port or a stream.

    The camera is calibrated from the rig's chessboard views unless a calibration is given.
    On the default virtual clock a move costs ``settings.move_ms`` of robot time but no wall
    time; ``realtime=True`` makes the moves take that long.
    """

    def __init__(self, world: World, noise: NoiseModel | None = None, seed: int = 0, *,
                 robot_id: str = "emulated-0", settings: PhysicalSettings | None = None,
                 calibration: CameraCalibration | None = None, realtime: bool = False) -> None:
        clock: Clock = RealClock() if realtime else VirtualClock()
        rig = EmulatedRig(world, noise, seed, clock)
        if calibration is None:
            pattern = RigCamera(rig, calibration_pattern=True)
            calibration = calibrate_camera([pattern.read() for _ in range(rig.calibration_views)])
        super().__init__(world, RigDriver(rig), RigCamera(rig), calibration,
                         robot_id=robot_id, settings=settings, clock=clock)
        self.rig = rig
