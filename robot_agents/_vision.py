"""The arm's vision (OpenCV): joint marks, target, obstacles, collisions, from camera frames.

Each frame is divided by an estimate of its own background (a grey closing then opening at a
scale larger than any mark or obstacle), which cancels uneven light: marks and obstacles are
then darker than ``dark_ratio`` of their surroundings, the target brighter than
``bright_ratio``. The four marks are dark blobs of a mark's size and shape; each centroid is
refined by weighting the pixels of its window by their darkness, then undistorted with the
camera calibration. They are named by walking the arm from the shoulder: the blob at the base,
then for each link the blob nearest to where the nominal kinematics of the commanded
configuration put the next joint, at about the link's length.

:meth:`ArmVision.survey`, run once on a frame at the start configuration, finds the scene: the
target (a filled bright disc) and the obstacles (large dark blobs, as rectangles in ideal pixels).
Every later frame re-measures the target where it is not covered by the arm. A link over an
obstacle, or a mark off the image, is a hit, as in :class:`ArmGeometry`. A frame in which the
marks cannot be found raises :class:`VisionError` and gives no observation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ._arm import ArmGeometry, ArmObservation, Config
from ._calibration import CameraCalibration
from ._errors import VisionError
from ._world import Rect, World

__all__ = [
    "ON_TARGET_PX",
    "SUCCESS_PX",
    "ArmVision",
    "Scene",
    "VisionConfig",
    "VisionReading",
    "background_ratio",
]

ON_TARGET_PX = 3.0
"""The OnTarget terminal holds below this end effector to target distance, px."""
SUCCESS_PX = 2.0
"""A reach succeeds at or below this distance, px."""

Point = tuple[float, float]


@dataclass(frozen=True)
class VisionConfig:
    """What the vision expects to see, and its thresholds."""

    mark_radius_px: float = 4.0
    """Radius of a joint mark, px."""
    dark_ratio: float = 0.45
    """A pixel darker than this fraction of its background is mark or obstacle."""
    bright_ratio: float = 1.18
    """A pixel brighter than this multiple of its background is target (or a mark's washer)."""
    background_px: int = 96
    """Scale of the background estimate, px: larger than any obstacle's smaller side."""
    min_obstacle_area_px: float = 120.0
    """Smallest dark blob taken for an obstacle, px^2."""
    link_tolerance: float = 0.3
    """Largest relative difference between a measured and a nominal link length."""
    joint_search: float = 0.45
    """Largest distance of a mark from its predicted place, in lengths of its link."""
    base_tolerance_px: float = 15.0
    """Largest distance of the shoulder mark from the world's base, px."""
    target_search_px: float = 40.0
    """Largest distance of the target from its nominal place in the survey, px."""
    target_tolerance_px: float = 6.0
    """Largest movement of the target between the survey and a later frame, px."""


@dataclass(frozen=True)
class Scene:
    """What does not move: found once, in ideal (undistorted) pixels."""

    target: Point
    """Target centre, px."""
    target_area_px: float
    """Area of the target blob in the frame, px^2 (to tell it from a partly covered one)."""
    base: Point
    """Shoulder pivot, px."""
    obstacles: tuple[Rect, ...]
    """Obstacles, as bounding rectangles, px."""


@dataclass(frozen=True)
class VisionReading:
    """Everything one frame says about the arm."""

    config: Config
    """Configuration the arm was commanded to."""
    raw_points: tuple[Point, ...]
    """Mark centroids in the frame before undistortion, px (predicted where off the image)."""
    points: tuple[Point, ...]
    """Undistorted mark positions: shoulder, elbow, wrist, end effector, px."""
    target: Point
    """Target centre, px (undistorted)."""
    target_seen: bool
    """The target was measured in this frame (False: covered, the survey's value is used)."""
    distance: float
    """End effector to target centre, px."""
    collided: bool
    """A link lies over an obstacle."""
    out_of_image: bool
    """A mark is off the image or cut by its border."""
    see: bool
    """The segment end effector -> target crosses no obstacle."""

    @property
    def hit(self) -> bool:
        """A collision or a mark off the image."""
        return self.collided or self.out_of_image

    @property
    def on_target(self) -> bool:
        """Distance below ON_TARGET_PX (the OnTarget terminal)."""
        return self.distance < ON_TARGET_PX

    @property
    def success(self) -> bool:
        """Distance at most SUCCESS_PX (a solved reach)."""
        return self.distance <= SUCCESS_PX

    def observation(self) -> ArmObservation:
        """The robot-interface observation of this frame."""
        return ArmObservation(config=self.config, points=self.points, hit=self.hit,
                              see=self.see, distance=self.distance)


def _grey(frame: np.ndarray) -> np.ndarray:
    if frame.ndim == 3:
        return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    return frame


def background_ratio(grey: np.ndarray, scale_px: int) -> np.ndarray:
    """Each pixel over its local background (dark and bright details removed), float32."""
    h, w = grey.shape
    factor = 4
    small = cv2.resize(grey, (max(1, w // factor), max(1, h // factor)),
                       interpolation=cv2.INTER_AREA)
    k = max(3, int(scale_px / factor) | 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    filled = cv2.morphologyEx(small, cv2.MORPH_CLOSE, kernel)
    flat = cv2.morphologyEx(filled, cv2.MORPH_OPEN, kernel)
    flat = cv2.GaussianBlur(flat, (5, 5), 0)
    background = cv2.resize(flat, (w, h), interpolation=cv2.INTER_LINEAR).astype(np.float32)
    return grey.astype(np.float32) / np.maximum(background, 1.0)


@dataclass(frozen=True)
class _Blob:
    centre: Point
    area: float
    box: tuple[int, int, int, int]  # x, y, w, h


class ArmVision:
    """Finds the arm, target and obstacles of one world in frames of one calibrated camera."""

    def __init__(self, world: World, calibration: CameraCalibration,
                 config: VisionConfig | None = None) -> None:
        self.world = world
        self.calibration = calibration
        self.config = config or VisionConfig()
        self.nominal = ArmGeometry(world)
        self.scene: Scene | None = None
        self._scene_geometry: ArmGeometry | None = None

    # -- the scene --------------------------------------------------------------------------

    def survey(self, frame: np.ndarray, config: Config) -> Scene:
        """Find target, obstacles and base in a frame taken at ``config``; keep them."""
        grey = self._grey_checked(frame)
        ratio = background_ratio(grey, self.config.background_px)
        target, area = self._survey_target(ratio)
        obstacles = self._survey_obstacles(ratio)
        marks = self._mark_blobs(ratio)
        base = self._find_base(marks, self.world.base)
        self.scene = Scene(target=target, target_area_px=area, base=base, obstacles=obstacles)
        scene_world = replace(self.world, target=target, obstacles=obstacles)
        self._scene_geometry = ArmGeometry(scene_world)
        self.read(frame, config)  # the survey frame must itself be a valid observation
        return self.scene

    def _survey_target(self, ratio: np.ndarray) -> tuple[Point, float]:
        candidates = self._target_blobs(ratio)
        prior = np.array(self.world.target)
        best: tuple[float, Point, float] | None = None
        for blob in candidates:
            ideal = self._undistort([blob.centre])[0]
            gap = float(np.hypot(*(ideal - prior)))
            if gap <= self.config.target_search_px and (best is None or gap < best[0]):
                best = (gap, (float(ideal[0]), float(ideal[1])), blob.area)
        if best is None:
            raise VisionError(f"no target (a white disc) within {self.config.target_search_px} "
                              f"px of {self.world.target}: check the world file and that the arm "
                              "does not cover the target at the start")
        return best[1], best[2]

    def _survey_obstacles(self, ratio: np.ndarray) -> tuple[Rect, ...]:
        ideal = self.calibration.undistort_image(ratio)
        dark = (ideal < self.config.dark_ratio).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
        large: np.ndarray = np.zeros_like(dark)
        for i in range(1, n):
            if stats[i, cv2.CC_STAT_AREA] >= self.config.min_obstacle_area_px:
                large[labels == i] = 1
        # Close the gaps a link or a washer leaves across an obstacle.
        large = cv2.morphologyEx(large, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
        n, _, stats, _ = cv2.connectedComponentsWithStats(large, connectivity=8)
        rects = []
        for i in range(1, n):
            x, y, w, h = (int(stats[i, c]) for c in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP,
                                                       cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
            rects.append(_edges(ideal, x, y, w, h))
        return tuple(sorted(rects, key=lambda r: (r.x0, r.y0)))

    # -- one frame --------------------------------------------------------------------------

    def read(self, frame: np.ndarray, config: Config) -> VisionReading:
        """Measure the arm in ``frame``, commanded to ``config``; VisionError if not found."""
        if self.scene is None or self._scene_geometry is None:
            raise VisionError("no scene yet: survey() a frame at the start configuration first")
        grey = self._grey_checked(frame)
        ratio = background_ratio(grey, self.config.background_px)
        blobs = self._mark_blobs(ratio)
        raw, points, off_image = self._assign(blobs, config)
        target, seen = self._current_target(ratio)
        geometry = self._scene_geometry
        cut = any(self._at_border(p, grey.shape) for p in raw)
        collided = any(geometry.segment_hits(points[i], points[i + 1])
                       for i in range(len(points) - 1))
        out = off_image or cut or not geometry_in_image(points, self.world)
        ex, ey = points[-1]
        return VisionReading(config=config, raw_points=raw, points=points, target=target,
                             target_seen=seen, distance=math.hypot(ex - target[0], ey - target[1]),
                             collided=collided, out_of_image=out,
                             see=not geometry.segment_hits(points[-1], target, radius=0.0))

    def _grey_checked(self, frame: np.ndarray) -> np.ndarray:
        if frame is None or frame.size == 0:
            raise VisionError("empty frame: the camera returned no image")
        grey = _grey(frame)
        if grey.shape != (self.calibration.height, self.calibration.width):
            raise VisionError(f"frame is {grey.shape[1]}x{grey.shape[0]}, the calibration is "
                              f"{self.calibration.width}x{self.calibration.height}: recalibrate")
        return grey

    def _undistort(self, points: Sequence[Point]) -> np.ndarray:
        return self.calibration.undistort_points(np.array(points, dtype=np.float64))

    def _at_border(self, point: Point, shape: tuple[int, ...]) -> bool:
        r = self.config.mark_radius_px
        return not (r <= point[0] <= shape[1] - 1 - r and r <= point[1] <= shape[0] - 1 - r)

    # -- marks ------------------------------------------------------------------------------

    def _mark_blobs(self, ratio: np.ndarray) -> list[_Blob]:
        r = self.config.mark_radius_px
        nominal = math.pi * r * r
        dark = (ratio < self.config.dark_ratio).astype(np.uint8)
        n, _, stats, centroids = cv2.connectedComponentsWithStats(dark, connectivity=8)
        blobs = []
        for i in range(1, n):
            x, y, w, h, area = (int(stats[i, c]) for c in (
                cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT,
                cv2.CC_STAT_AREA))
            if not 0.3 * nominal <= area <= 2.2 * nominal:
                continue
            if max(w, h) > 2.8 * r + 2 or min(w, h) < r or area < 0.5 * w * h:
                continue
            centre = _refine_dark(ratio, float(centroids[i][0]), float(centroids[i][1]), r + 1.5)
            blobs.append(_Blob(centre, float(area), (x, y, w, h)))
        return blobs

    def _find_base(self, blobs: list[_Blob], prior: Point) -> Point:
        if blobs:
            ideal = self._undistort([b.centre for b in blobs])
            gaps = np.hypot(ideal[:, 0] - prior[0], ideal[:, 1] - prior[1])
            best = int(np.argmin(gaps))
            if gaps[best] <= self.config.base_tolerance_px:
                return float(ideal[best, 0]), float(ideal[best, 1])
        raise VisionError(f"no shoulder mark within {self.config.base_tolerance_px} px of the "
                          f"base {prior}: is the arm in view and lit?")

    def _assign(self, blobs: list[_Blob], config: Config,
                ) -> tuple[tuple[Point, ...], tuple[Point, ...], bool]:
        """Name the blobs shoulder..end effector; returns raw points, ideal points, off-image."""
        assert self.scene is not None
        ideal = self._undistort([b.centre for b in blobs]) if blobs else np.zeros((0, 2))
        predicted = self.nominal.points(config)
        base = np.array(self.scene.base)
        gaps = np.hypot(*(ideal - base).T) if blobs else np.zeros(0)
        if not blobs or float(gaps.min()) > self.config.base_tolerance_px:
            where = tuple(round(float(v), 1) for v in base)
            raise VisionError(f"found {len(blobs)} mark-like blobs but none at the shoulder "
                              f"{where}: the arm is hidden or the light changed")
        chain = [int(np.argmin(gaps))]
        points = [ideal[chain[0]]]
        raw = [blobs[chain[0]].centre]
        off_image = False
        for link in range(1, 4):
            length = self.world.links[link - 1]
            expected = points[-1] + (np.array(predicted[link]) - np.array(predicted[link - 1]))
            pick = self._nearest(ideal, chain, points[-1], expected, length)
            if pick is None:
                if self._inside_image(expected):
                    raise VisionError(f"mark {link + 1} of 4 not found near "
                                      f"{tuple(round(float(v), 1) for v in expected)} (found "
                                      f"{len(blobs)} mark-like blobs): grab another frame")
                off_image = True
                points.append(expected)
                raw.append(tuple(float(v) for v in self.calibration.distort_points(
                    [expected])[0]))  # type: ignore[arg-type]
                continue
            chain.append(pick)
            points.append(ideal[pick])
            raw.append(blobs[pick].centre)
        return (tuple((float(x), float(y)) for x, y in raw),
                tuple((float(x), float(y)) for x, y in points), off_image)

    def _nearest(self, ideal: np.ndarray, used: list[int], previous: np.ndarray,
                 expected: np.ndarray, length: float) -> int | None:
        best, best_gap = None, self.config.joint_search * length
        for i, point in enumerate(ideal):
            if i in used:
                continue
            measured = float(np.hypot(*(point - previous)))
            if abs(measured - length) > self.config.link_tolerance * length:
                continue
            gap = float(np.hypot(*(point - expected)))
            if gap <= best_gap:
                best, best_gap = i, gap
        return best

    def _inside_image(self, point: np.ndarray) -> bool:
        r = self.config.mark_radius_px
        return bool(r <= point[0] <= self.world.width - 1 - r
                    and r <= point[1] <= self.world.height - 1 - r)

    # -- target -----------------------------------------------------------------------------

    def _target_blobs(self, ratio: np.ndarray) -> list[_Blob]:
        radius = self.world.target_radius
        nominal = math.pi * radius * radius
        bright = (ratio > self.config.bright_ratio).astype(np.uint8)
        n, _, stats, centroids = cv2.connectedComponentsWithStats(bright, connectivity=8)
        blobs = []
        for i in range(1, n):
            x, y, w, h, area = (int(stats[i, c]) for c in (
                cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT,
                cv2.CC_STAT_AREA))
            if not 0.35 * nominal <= area <= 2.5 * nominal or area < 0.55 * w * h:
                continue
            cx, cy = float(centroids[i][0]), float(centroids[i][1])
            if ratio[round(cy), round(cx)] <= self.config.bright_ratio:
                continue  # a ring (a mark's washer), not a filled disc
            blobs.append(_Blob(_refine_bright(ratio, cx, cy, radius + 1.5), float(area),
                               (x, y, w, h)))
        return blobs

    def _current_target(self, ratio: np.ndarray) -> tuple[Point, bool]:
        assert self.scene is not None
        survey = np.array(self.scene.target)
        for blob in self._target_blobs(ratio):
            if abs(blob.area - self.scene.target_area_px) > 0.25 * self.scene.target_area_px:
                continue
            ideal = self._undistort([blob.centre])[0]
            if float(np.hypot(*(ideal - survey))) <= self.config.target_tolerance_px:
                return (float(ideal[0]), float(ideal[1])), True
        return self.scene.target, False


def geometry_in_image(points: Sequence[Point], world: World) -> bool:
    """Every point inside the world's image."""
    return all(0.0 <= x < world.width and 0.0 <= y < world.height for x, y in points)


def _edges(ratio: np.ndarray, x: int, y: int, w: int, h: int) -> Rect:
    """Sub-pixel sides of a dark rectangle whose mask box is (x, y, w, h).

    Each side's position is the box side moved out by the summed darkness (0..1, as coverage)
    of the pixels in a 3-pixel band across it, taken as the median along the side."""
    height, width = ratio.shape
    inner = ratio[y + 1:y + h - 1, x + 1:x + w - 1]
    dark = float(np.median(inner)) if inner.size else float(ratio[y:y + h, x:x + w].min())
    rows, cols = slice(y + 1, max(y + 2, y + h - 1)), slice(x + 1, max(x + 2, x + w - 1))

    def cover(band: np.ndarray, axis: int) -> float:
        darkness = np.clip((1.0 - band) / max(1e-6, 1.0 - dark), 0.0, 1.0)
        return float(np.median(darkness, axis=axis).sum())

    # At the image border the rectangle may go on beyond it: keep the box side there.
    right, bottom = x + w - 1, y + h - 1
    x0 = x - 0.5 if x < 2 else x + 0.5 - cover(ratio[rows, x - 2:x + 1], 0)
    x1 = right + 0.5 if right + 2 >= width else right - 0.5 + cover(ratio[rows, right:right + 3], 0)
    y0 = y - 0.5 if y < 2 else y + 0.5 - cover(ratio[y - 2:y + 1, cols], 1)
    y1 = (bottom + 0.5 if bottom + 2 >= height
          else bottom - 0.5 + cover(ratio[bottom:bottom + 3, cols], 1))
    return Rect(x0, y0, x1, y1)


def _window(ratio: np.ndarray, cx: float, cy: float, radius: float,
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    h, w = ratio.shape
    x0, x1 = max(0, math.floor(cx - radius)), min(w, math.ceil(cx + radius) + 1)
    y0, y1 = max(0, math.floor(cy - radius)), min(h, math.ceil(cy + radius) + 1)
    patch = ratio[y0:y1, x0:x1]
    yy, xx = np.mgrid[y0:y1, x0:x1]
    inside = (xx - cx) ** 2 + (yy - cy) ** 2 <= radius * radius
    return patch, xx, yy, inside


def _refine_dark(ratio: np.ndarray, cx: float, cy: float, radius: float) -> Point:
    """Centroid of darkness in a disc around (cx, cy): anti-aliased edges count by coverage."""
    for _ in range(3):
        patch, xx, yy, inside = _window(ratio, cx, cy, radius)
        values = patch[inside]
        if values.size < 4:
            break
        light, dark = float(np.percentile(values, 90)), float(values.min())
        if light - dark < 1e-6:
            break
        weight = np.clip((light - patch) / (light - dark), 0.0, 1.0) * inside
        total = float(weight.sum())
        if total <= 0:
            break
        cx, cy = float((weight * xx).sum() / total), float((weight * yy).sum() / total)
    return cx, cy


def _refine_bright(ratio: np.ndarray, cx: float, cy: float, radius: float) -> Point:
    """Centroid of brightness above the background in a disc around (cx, cy)."""
    for _ in range(3):
        patch, xx, yy, inside = _window(ratio, cx, cy, radius)
        values = patch[inside]
        if values.size < 4:
            break
        top = float(np.percentile(values, 90))
        if top <= 1.0:
            break
        weight = np.clip((patch - 1.0) / (top - 1.0), 0.0, 1.0) * inside
        total = float(weight.sum())
        if total <= 0:
            break
        cx, cy = float((weight * xx).sum() / total), float((weight * yy).sum() / total)
    return cx, cy
