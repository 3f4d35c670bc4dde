"""What a finished run leaves in its directory: summary.json, best_program.txt, the curve.

The curve is drawn with OpenCV (already needed for the camera): it imports and draws in a
fraction of the time a plotting library takes, and a run's process ends right after it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._errors import ReportError

__all__ = ["write_fitness_curve", "write_run_outputs"]

Image = NDArray[np.uint8]

_WIDTH, _HEIGHT = 640, 400
# Frame of the plot area in pixels; its left edge follows the widest y tick label.
_TOP, _BOTTOM, _RIGHT = 34, 338, 622
_Y_LABEL_ROOM = 30
"""Pixels left of the y tick labels for the rotated y label."""
_TICK = 4
"""Length of a tick mark outside the frame, in pixels."""
_INSET = 6
"""Pixels between the frame and the axis limits, so a curve at a limit is not hidden by it."""

_INK = (40, 40, 40)
_GRID = (228, 228, 228)
_CURVE = (180, 119, 31)
"""The curve's colour (BGR): a mid blue."""
_TICK_SCALE, _LABEL_SCALE, _TITLE_SCALE = 0.4, 0.45, 0.55
"""Font scales (OpenCV Hershey simplex) of tick labels, axis labels and the title."""

X_LABEL = "generation-equivalents (evaluations / population)"
Y_LABEL = "best fitness (1000 - distance px)"


def write_run_outputs(run_dir: Path, summary: dict[str, Any],
                      history: Sequence[Sequence[float]], population: int,
                      curve: bool = True) -> None:
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (run_dir / "best_program.txt").write_text(summary["best_program"] + "\n")
    rows = ["evaluations,generations,best_fitness"]
    rows += [f"{int(e)},{e / population:.4f},{f:.4f}" for e, f in history]
    (run_dir / "fitness_curve.csv").write_text("\n".join(rows) + "\n")
    if curve:
        write_fitness_curve(run_dir / "fitness_curve.png", history, population, summary)


def write_fitness_curve(path: Path, history: Sequence[Sequence[float]], population: int,
                        summary: dict[str, Any]) -> None:
    """Best fitness against generation-equivalents, as a step plot, into a 640x400 PNG.

    Raises ReportError naming ``path`` when the image cannot be written.
    """
    gens, best = _steps(history, population, summary["evaluations"])
    x_ticks = _nice_ticks(0.0, max(gens, default=summary["evaluations"] / population) or 1.0,
                          max_intervals=7)
    finite = [f for f in best if math.isfinite(f)]
    y_ticks = _nice_ticks(min(finite, default=0.0), max(finite, default=1.0))
    y_labels = _tick_labels(y_ticks)
    left = _Y_LABEL_ROOM + max(_text_width(label, _TICK_SCALE) for label in y_labels) + 10
    x_axis = _Axis(x_ticks, left + _INSET, _RIGHT - _INSET)
    y_axis = _Axis(y_ticks, _BOTTOM - _INSET, _TOP + _INSET)
    image = np.full((_HEIGHT, _WIDTH, 3), 255, np.uint8)
    _draw_grid(image, left, x_axis, y_axis)
    if gens:
        _draw_steps(image, x_axis.pixels(gens), y_axis.pixels(best))
    _draw_frame(image, left, x_axis, y_axis, y_labels)
    _draw_labels(image, _title(summary), left)
    _write(path, image)


@dataclass(frozen=True)
class _Axis:
    """One axis: its ticks (the first and last are its limits) and where the limits are drawn."""

    ticks: list[float]
    """Tick values in data units, ascending; at least two."""
    pixel_lo: int
    """Pixel coordinate of the first tick."""
    pixel_hi: int
    """Pixel coordinate of the last tick."""

    def pixel(self, value: float) -> int:
        lo, hi = self.ticks[0], self.ticks[-1]
        fraction = (value - lo) / (hi - lo)
        # A broken evaluation's fitness is -inf: it sits on the bottom edge, not off the image.
        fraction = 0.0 if math.isnan(fraction) else min(max(fraction, 0.0), 1.0)
        return round(self.pixel_lo + fraction * (self.pixel_hi - self.pixel_lo))

    def pixels(self, values: Sequence[float]) -> list[int]:
        return [self.pixel(value) for value in values]


def _steps(history: Sequence[Sequence[float]], population: int,
           evaluations: int) -> tuple[list[float], list[float]]:
    """Corners of the best-so-far curve, held to the run's last evaluation."""
    gens = [e / population for e, _ in history]
    best = [float(f) for _, f in history]
    if history:
        gens.append(max(gens[-1], evaluations / population))
        best.append(best[-1])
    return gens, best


def _nice_ticks(lo: float, hi: float, max_intervals: int = 6) -> list[float]:
    """Ticks 1, 2 or 5 x 10^k apart, the first <= lo and the last >= hi: as many as fit.

    A range of one value is widened around it, so there are always at least two ticks.
    """
    lo, hi = min(lo, hi), max(lo, hi)
    if hi == lo:
        pad = max(abs(lo) * 0.01, 0.5)
        lo, hi = lo - pad, hi + pad
    # No smaller step fits; rounding the limits out to whole steps may need a larger one.
    step = _nice_step((hi - lo) / max_intervals)
    while len(ticks := _ticks_covering(lo, hi, step)) - 1 > max_intervals:
        step = _nice_step(step * 1.5)
    return ticks


def _ticks_covering(lo: float, hi: float, step: float) -> list[float]:
    # The tolerance keeps a limit that is a multiple of the step from gaining an extra tick.
    first = math.floor(lo / step + 1e-9)
    last = math.ceil(hi / step - 1e-9)
    return [k * step for k in range(first, last + 1)]


def _nice_step(raw: float) -> float:
    """The smallest 1, 2 or 5 x 10^k at least ``raw`` (> 0)."""
    magnitude = 10.0 ** math.floor(math.log10(raw))
    return next(m * magnitude for m in (1.0, 2.0, 5.0, 10.0) if raw <= m * magnitude * 1.000001)


def _tick_labels(ticks: Sequence[float]) -> list[str]:
    """The ticks with as many decimals as their spacing needs."""
    decimals = max(0, -math.floor(math.log10(ticks[1] - ticks[0]) + 1e-9))
    return [f"{tick:.{decimals}f}" for tick in ticks]


def _title(summary: dict[str, Any]) -> str:
    outcome = "solved" if summary["solved"] else "not solved"
    return f"{summary['task']} env {summary['env']} seed {summary['seed']}: {outcome}"


def _draw_grid(image: Image, left: int, x_axis: _Axis, y_axis: _Axis) -> None:
    import cv2

    for x in x_axis.pixels(x_axis.ticks):
        cv2.line(image, (x, _TOP), (x, _BOTTOM), _GRID, 1, cv2.LINE_AA)
    for y in y_axis.pixels(y_axis.ticks):
        cv2.line(image, (left, y), (_RIGHT, y), _GRID, 1, cv2.LINE_AA)


def _draw_steps(image: Image, xs: Sequence[int], ys: Sequence[int]) -> None:
    """A post step plot: each value holds until the next x, then the curve jumps."""
    import cv2

    corners = np.empty((2 * len(xs) - 1, 2), np.int32)
    corners[0::2, 0], corners[0::2, 1] = xs, ys
    corners[1::2, 0], corners[1::2, 1] = xs[1:], ys[:-1]
    cv2.polylines(image, [corners], False, _CURVE, 2, cv2.LINE_AA)


def _draw_frame(image: Image, left: int, x_axis: _Axis, y_axis: _Axis,
                y_labels: Sequence[str]) -> None:
    import cv2

    cv2.rectangle(image, (left, _TOP), (_RIGHT, _BOTTOM), _INK, 1, cv2.LINE_AA)
    for x, label in zip(x_axis.pixels(x_axis.ticks), _tick_labels(x_axis.ticks), strict=True):
        cv2.line(image, (x, _BOTTOM), (x, _BOTTOM + _TICK), _INK, 1, cv2.LINE_AA)
        _put_text(image, label, (x, _BOTTOM + _TICK + 10), _TICK_SCALE, align=0.5)
    for y, label in zip(y_axis.pixels(y_axis.ticks), y_labels, strict=True):
        cv2.line(image, (left - _TICK, y), (left, y), _INK, 1, cv2.LINE_AA)
        _put_text(image, label, (left - _TICK - 4, y), _TICK_SCALE, align=1.0)


def _draw_labels(image: Image, title: str, left: int) -> None:
    middle = (left + _RIGHT) // 2
    _put_text(image, title, (_WIDTH // 2, _TOP // 2), _fit(title, _WIDTH - 10, _TITLE_SCALE))
    _put_text(image, X_LABEL, (middle, _BOTTOM + 44), _fit(X_LABEL, _RIGHT - left, _LABEL_SCALE))
    scale = _fit(Y_LABEL, _BOTTOM - _TOP, _LABEL_SCALE)
    _put_vertical_text(image, Y_LABEL, (_Y_LABEL_ROOM // 2, (_TOP + _BOTTOM) // 2), scale)


def _put_text(image: Image, text: str, anchor: tuple[int, int], scale: float,
              align: float = 0.5) -> None:
    """Text whose vertical middle is at anchor's y, and the ``align`` fraction of it at its x."""
    import cv2

    (width, height), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    origin = (round(anchor[0] - align * width), anchor[1] + height // 2)
    cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, _INK, 1, cv2.LINE_AA)


def _put_vertical_text(image: Image, text: str, centre: tuple[int, int], scale: float) -> None:
    """Text reading bottom to top, centred on ``centre``: drawn level on a strip, then turned."""
    import cv2

    (width, height), baseline = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    level = np.full((height + baseline + 4, width + 4, 3), 255, np.uint8)
    cv2.putText(level, text, (2, height + 2), cv2.FONT_HERSHEY_SIMPLEX, scale, _INK, 1,
                cv2.LINE_AA)
    turned = cv2.rotate(level, cv2.ROTATE_90_COUNTERCLOCKWISE)
    top, left = centre[1] - turned.shape[0] // 2, centre[0] - turned.shape[1] // 2
    region = image[top:top + turned.shape[0], left:left + turned.shape[1]]
    # Dark text on white: the darker of the two keeps whatever is already drawn there.
    np.minimum(region, turned, out=region)


def _fit(text: str, max_width: int, scale: float) -> float:
    """``scale``, or smaller so that ``text`` is at most ``max_width`` pixels wide."""
    # Text width is not quite proportional to the scale: shrink until it really fits.
    while scale > 0.2 and _text_width(text, scale) > max_width:
        scale *= min(0.95, max_width / _text_width(text, scale))
    return scale


def _text_width(text: str, scale: float) -> int:
    import cv2

    (width, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    return int(width)


def _write(path: Path, image: Image) -> None:
    import cv2

    if not path.parent.is_dir():
        raise ReportError(f"cannot write the fitness curve {path}: the directory "
                          f"{path.parent} does not exist; create it or choose another path")
    try:
        written = cv2.imwrite(str(path), image)
    except cv2.error as exc:  # e.g. a name whose extension no image writer knows
        raise ReportError(f"cannot write the fitness curve {path}: {exc}; "
                          "give it a .png name") from exc
    if not written:
        raise ReportError(f"cannot write the fitness curve {path}: OpenCV could not write "
                          "the file; check that its directory is writable and has space")
