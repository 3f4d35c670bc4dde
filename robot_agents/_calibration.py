"""Camera calibration from views of a chessboard, and undistortion with its result.

Procedure: show the camera a chessboard of ``BOARD_PATTERN`` inner corners (9 x 6, any
square size) at a dozen or more poses that together cover the image, tilted up to about 30
degrees; :func:`collect_board_views` keeps the frames in which the board is found,
:func:`calibrate_camera` runs ``cv2.calibrateCamera`` on them. The model is a pinhole camera
with square pixels and radial distortion (k1, k2): tangential distortion and k3 are held at zero,
which suits small-sensor lenses and keeps a dozen views enough. The emulators show such a board
through their lens on their calibration stream.

Undistorted points are expressed with the calibrated camera matrix, so they are the pixels of
an ideal camera at the same place; the arm's world files are drawn in those pixels.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ._errors import CalibrationError

__all__ = [
    "BOARD_PATTERN",
    "CameraCalibration",
    "calibrate_camera",
    "collect_board_views",
    "find_board",
]

BOARD_PATTERN = (9, 6)
"""Inner corners (columns, rows) of the calibration chessboard."""
MIN_VIEWS = 6
"""Fewest views with the board found that a calibration accepts."""

_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 1e-4)
_UNDISTORT = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 1e-9)


@dataclass(frozen=True)
class CameraCalibration:
    """A calibrated camera: intrinsics, distortion, and how well they fit."""

    width: int
    """Image width the calibration holds for, px."""
    height: int
    """Image height, px."""
    camera_matrix: tuple[tuple[float, float, float], ...]
    """3x3 camera matrix (fx, fy, cx, cy in px)."""
    distortion: tuple[float, ...]
    """OpenCV distortion coefficients k1, k2, p1, p2, k3 (dimensionless)."""
    rms_px: float
    """Root-mean-square reprojection error of the chessboard corners, px."""
    views: int
    """Chessboard views used."""

    @classmethod
    def identity(cls, width: int, height: int) -> CameraCalibration:
        """No correction at all: undistortion returns points as measured."""
        f = float(max(width, height))
        matrix = ((f, 0.0, (width - 1) / 2.0), (0.0, f, (height - 1) / 2.0), (0.0, 0.0, 1.0))
        return cls(width, height, matrix, (0.0, 0.0, 0.0, 0.0, 0.0), 0.0, 0)

    @property
    def matrix(self) -> np.ndarray:
        """The camera matrix as an array."""
        return np.array(self.camera_matrix, dtype=np.float64)

    @property
    def coefficients(self) -> np.ndarray:
        """The distortion coefficients as an array."""
        return np.array(self.distortion, dtype=np.float64)

    @property
    def calibration_class(self) -> str:
        """Coarse name of this camera model (focal length to 5 px, k1 and k2 to 0.05).

        Robots whose calibrations round to the same name see the arm alike, so a small drift
        between two calibrations of one camera does not split their memo space."""
        f = 5 * round(self.matrix[0, 0] / 5)
        k1, k2 = (round(v * 20) / 20 + 0.0 for v in self.distortion[:2])
        return f"cam{self.width}x{self.height}-f{f}-k{k1:+.2f}{k2:+.2f}"

    def undistort_points(self, points: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
        """Frame points (N, 2), px -> the ideal camera's points, px."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
        if not pts.size:
            return np.zeros((0, 2))
        out = cv2.undistortPoints(pts, self.matrix, self.coefficients, P=self.matrix,
                                  criteria=_UNDISTORT)
        return out.reshape(-1, 2)

    def distort_points(self, points: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
        """The ideal camera's points (N, 2) -> where this lens shows them, px."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        k = self.matrix
        normalized = np.column_stack([(pts[:, 0] - k[0, 2]) / k[0, 0],
                                      (pts[:, 1] - k[1, 2]) / k[1, 1], np.ones(len(pts))])
        out, _ = cv2.projectPoints(normalized, np.zeros(3), np.zeros(3), k, self.coefficients)
        return out.reshape(-1, 2)

    @cached_property
    def _maps(self) -> tuple[np.ndarray, np.ndarray]:
        return cv2.initUndistortRectifyMap(self.matrix, self.coefficients, None, self.matrix,
                                           (self.width, self.height), cv2.CV_32FC1)

    def undistort_image(self, image: np.ndarray) -> np.ndarray:
        """The frame as the ideal camera would see it."""
        self._check_size(image)
        map_x, map_y = self._maps
        return cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def _check_size(self, image: np.ndarray) -> None:
        if image.shape[1] != self.width or image.shape[0] != self.height:
            raise CalibrationError(f"frame is {image.shape[1]}x{image.shape[0]} but the camera "
                                   f"was calibrated at {self.width}x{self.height}: recalibrate "
                                   "or set the camera's resolution")

    def to_dict(self) -> dict[str, object]:
        """Plain-data form (JSON)."""
        return {"format": 1, "width": self.width, "height": self.height,
                "camera_matrix": [list(r) for r in self.camera_matrix],
                "distortion": list(self.distortion), "rms_px": self.rms_px, "views": self.views}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CameraCalibration:
        """Inverse of :meth:`to_dict`."""
        try:
            rows = tuple(tuple(float(v) for v in row) for row in data["camera_matrix"])
            distortion = tuple(float(v) for v in data["distortion"])
            width, height = int(data["width"]), int(data["height"])
            rms, views = float(data["rms_px"]), int(data["views"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"bad camera calibration data ({exc}): recalibrate") from exc
        if len(rows) != 3 or any(len(r) != 3 for r in rows) or len(distortion) != 5:
            raise CalibrationError("a calibration needs a 3x3 camera matrix and 5 distortion "
                                   "coefficients: recalibrate")
        return cls(width, height, rows, distortion, rms, views)  # type: ignore[arg-type]

    def save(self, path: str | Path) -> None:
        """Write as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> CameraCalibration:
        """Read a file written by :meth:`save`."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise CalibrationError(f"cannot read camera calibration {path}: {exc}") from exc
        if not isinstance(data, dict):
            raise CalibrationError(f"{path}: not a camera calibration")
        return cls.from_dict(data)


def _grey(frame: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame


def find_board(frame: np.ndarray, pattern: tuple[int, int] = BOARD_PATTERN) -> np.ndarray | None:
    """Sub-pixel positions (N, 2) of the chessboard's inner corners, or None if not found."""
    grey = _grey(frame)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(grey, pattern, flags=flags)
    if not found:
        return None
    refined = cv2.cornerSubPix(grey, corners.astype(np.float32), (4, 4), (-1, -1), _SUBPIX)
    points = np.asarray(refined, dtype=np.float64).reshape(-1, 2)
    return points if _regular(points, pattern) else None


def _regular(corners: np.ndarray, pattern: tuple[int, int]) -> bool:
    """True when the corners form a smooth grid in row order.

    The detector now and then strings a few corners of one row in the wrong order; a lens bends
    the grid only gently, so any second difference along a row or a column larger than a
    quarter of the square's size marks such a view."""
    cols, rows = pattern
    grid = corners.reshape(rows, cols, 2)
    along_rows = np.linalg.norm(grid[:, 2:] - 2 * grid[:, 1:-1] + grid[:, :-2], axis=2)
    along_cols = np.linalg.norm(grid[2:] - 2 * grid[1:-1] + grid[:-2], axis=2)
    square = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2)))
    return max(float(along_rows.max()), float(along_cols.max())) < 0.25 * square


def _object_points(pattern: tuple[int, int]) -> np.ndarray:
    cols, rows = pattern
    grid = np.zeros((rows * cols, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
    return grid


def calibrate_camera(frames: Iterable[np.ndarray], pattern: tuple[int, int] = BOARD_PATTERN,
                     min_views: int = MIN_VIEWS) -> CameraCalibration:
    """Calibrate from frames showing the chessboard; frames without it are skipped."""
    views: list[np.ndarray] = []
    size: tuple[int, int] | None = None
    for frame in frames:
        size = (frame.shape[1], frame.shape[0])
        corners = find_board(frame, pattern)
        if corners is not None and not _repeats(corners, views):
            views.append(corners)
    if size is None or len(views) < min_views:
        raise CalibrationError(f"the chessboard ({pattern[0]}x{pattern[1]} inner corners) was "
                               f"found in {len(views)} distinct views, {min_views} needed: show "
                               "it at more poses, whole and well lit")
    width, height = size
    guess = np.array([[1.0, 0.0, width / 2.0], [0.0, 1.0, height / 2.0], [0.0, 0.0, 1.0]])
    flags = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3 | cv2.CALIB_FIX_ASPECT_RATIO
    grid = _object_points(pattern)
    try:
        rms, matrix, coefficients, _, _ = cv2.calibrateCamera(
            [grid] * len(views), [v.astype(np.float32).reshape(-1, 1, 2) for v in views],
            size, guess, np.zeros(5), flags=flags)
    except cv2.error as exc:
        raise CalibrationError(f"cv2.calibrateCamera failed ({exc}); show the board at more "
                               "varied poses") from exc
    if not math.isfinite(rms):
        raise CalibrationError("calibration did not converge: show the board at more poses")
    coefficients = np.asarray(coefficients, dtype=np.float64).ravel()[:5]
    rows = tuple((float(r[0]), float(r[1]), float(r[2])) for r in matrix)
    return CameraCalibration(width, height, rows, tuple(float(v) for v in coefficients),
                             float(rms), len(views))


def _repeats(corners: np.ndarray, views: list[np.ndarray]) -> bool:
    """True when a view of the same pose (every corner within a pixel) is already kept."""
    return any(float(np.abs(corners - v).max()) < 1.0 for v in views)


def collect_board_views(read_frame: Callable[[], np.ndarray], views: int = 12,
                        max_frames: int = 120, pattern: tuple[int, int] = BOARD_PATTERN,
                        ) -> list[np.ndarray]:
    """Read frames until ``views`` distinct chessboard poses are seen (or ``max_frames``)."""
    kept: list[np.ndarray] = []
    corners_kept: list[np.ndarray] = []
    for _ in range(max_frames):
        frame = read_frame()
        corners = find_board(frame, pattern)
        if corners is None or _repeats(corners, corners_kept):
            continue
        kept.append(frame)
        corners_kept.append(corners)
        if len(kept) >= views:
            break
    return kept
