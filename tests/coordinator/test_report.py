"""The fitness curve image: a readable step plot of best fitness, and errors that name the file."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coordinator import CoordinatorError, ReportError, write_fitness_curve
from coordinator._report import _nice_ticks, _tick_labels

POPULATION = 30


def _summary(evaluations: int, solved: bool = False) -> dict[str, Any]:
    return {"task": "reaching", "env": "A", "seed": 5, "solved": solved,
            "evaluations": evaluations}


def _draw(tmp_path: Path, history: list[tuple[int, float]], evaluations: int) -> np.ndarray:
    path = tmp_path / "fitness_curve.png"
    write_fitness_curve(path, history, POPULATION, _summary(evaluations))
    image = cv2.imread(str(path))
    assert image is not None, "the PNG does not decode"
    return image


def _curve_mask(image: np.ndarray) -> np.ndarray:
    """Pixels of the blue curve: the only place where blue clearly outweighs red."""
    blue, red = image[:, :, 0].astype(int), image[:, :, 2].astype(int)
    return (blue - red) > 80


def _mean_curve_row(mask: np.ndarray, columns: slice) -> float:
    rows, _ = np.nonzero(mask[:, columns])
    assert rows.size > 0, "no curve pixels in these columns"
    return float(rows.mean())


def _thirds(mask: np.ndarray) -> tuple[slice, slice]:
    """Left and right thirds of the columns the curve spans."""
    columns = np.nonzero(mask.any(axis=0))[0]
    first, last = int(columns.min()), int(columns.max())
    third = (last - first) // 3
    return slice(first, first + third), slice(last - third, last + 1)


def test_the_image_is_a_white_640x400_chart_with_a_blue_curve(tmp_path: Path) -> None:
    history = [(POPULATION * k, 400.0 + 50.0 * k) for k in range(1, 8)]
    image = _draw(tmp_path, history, POPULATION * 10)
    assert image.shape == (400, 640, 3)
    white = (image > 245).all(axis=2)
    assert white.mean() > 0.8
    assert _curve_mask(image).sum() > 300
    # Axes, ticks and text are drawn too: plenty of dark pixels that are not the curve.
    assert ((image < 100).all(axis=2)).sum() > 1000


@pytest.mark.parametrize("slope", [1.0, -1.0])
def test_the_curve_rises_on_the_image_when_the_fitness_rises(tmp_path: Path,
                                                              slope: float) -> None:
    history = [(POPULATION * k, 500.0 + slope * 40.0 * k) for k in range(1, 9)]
    mask = _curve_mask(_draw(tmp_path, history, POPULATION * 9))
    left, right = _thirds(mask)
    left_row, right_row = _mean_curve_row(mask, left), _mean_curve_row(mask, right)
    # Image rows grow downwards: a higher fitness is a smaller row.
    assert (right_row < left_row) if slope > 0 else (right_row > left_row)


def test_each_value_holds_until_the_next_improvement(tmp_path: Path) -> None:
    # Low from generation 1 to 10, high only from 10 on: a post step stays low in between.
    history = [(POPULATION, 0.0), (POPULATION * 10, 100.0)]
    mask = _curve_mask(_draw(tmp_path, history, POPULATION * 10))
    left, _ = _thirds(mask)
    rows, _ = np.nonzero(mask[:, left])
    assert np.median(rows) > 200, "the curve jumps before the improvement"


def test_the_curve_extends_to_the_last_evaluation(tmp_path: Path) -> None:
    history = [(POPULATION, 10.0), (POPULATION * 2, 20.0)]
    columns = []
    for evaluations in (POPULATION * 2, POPULATION * 20):
        drawn = np.nonzero(_curve_mask(_draw(tmp_path, history, evaluations)).any(axis=0))[0]
        columns.append((int(drawn.min()), int(drawn.max())))
    (short_start, short_end), (long_start, long_end) = columns
    # Both reach the right edge of the plot; held for 18 more generations on a 0..20 axis,
    # the curve that starts at generation 1 starts much further left than on a 0..2 axis.
    assert short_end > 560 and long_end > 560
    assert long_start < short_start - 150


def test_an_empty_history_still_draws_the_axes(tmp_path: Path) -> None:
    image = _draw(tmp_path, [], 0)
    assert image.shape == (400, 640, 3)
    assert not _curve_mask(image).any()
    assert ((image < 100).all(axis=2)).sum() > 500


def test_a_broken_first_evaluation_is_drawn_on_the_bottom_edge(tmp_path: Path) -> None:
    history = [(POPULATION, -math.inf), (POPULATION * 3, 900.0), (POPULATION * 4, 950.0)]
    mask = _curve_mask(_draw(tmp_path, history, POPULATION * 6))
    rows, _ = np.nonzero(mask)
    assert rows.max() > 300 and rows.min() < 60


def test_a_missing_directory_raises_the_coordinators_error_naming_the_path(
        tmp_path: Path) -> None:
    path = tmp_path / "no" / "such" / "fitness_curve.png"
    with pytest.raises(ReportError, match=str(path)) as raised:
        write_fitness_curve(path, [(POPULATION, 1.0)], POPULATION, _summary(POPULATION))
    assert isinstance(raised.value, CoordinatorError)
    assert not path.exists()


def test_a_path_opencv_cannot_write_raises_naming_the_path(tmp_path: Path) -> None:
    taken = tmp_path / "fitness_curve.png"
    taken.mkdir()  # a directory where the file should go
    with pytest.raises(ReportError, match=str(taken)):
        write_fitness_curve(taken, [], POPULATION, _summary(0))
    unknown = tmp_path / "fitness_curve.unknown"
    with pytest.raises(ReportError, match=str(unknown)):
        write_fitness_curve(unknown, [], POPULATION, _summary(0))


def test_nice_ticks_of_a_typical_range() -> None:
    assert _nice_ticks(0.0, 7.3) == pytest.approx([0.0, 2.0, 4.0, 6.0, 8.0])
    assert _nice_ticks(400.0, 950.0) == pytest.approx([400.0 + 100.0 * k for k in range(7)])


@pytest.mark.parametrize("value", [0.0, 5.0, -3.0, 999.5, 1e6])
def test_a_range_of_one_value_gets_ticks_around_it(value: float) -> None:
    ticks = _nice_ticks(value, value)
    assert len(ticks) >= 2 and all(math.isfinite(t) for t in ticks)
    assert ticks[0] < value < ticks[-1]


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e4, 1e4), st.floats(1e-3, 1e5))
def test_ticks_are_1_2_5_steps_that_cover_the_range(lo: float, span: float) -> None:
    hi = lo + span
    ticks = _nice_ticks(lo, hi)
    step = ticks[1] - ticks[0]
    assert np.allclose(np.diff(ticks), step, rtol=1e-6, atol=0.0)
    mantissa = step / 10.0 ** math.floor(math.log10(step) + 1e-9)
    assert min(abs(mantissa - m) for m in (1.0, 2.0, 5.0)) < 1e-6
    assert ticks[0] <= lo + step * 1e-6 and ticks[-1] >= hi - step * 1e-6
    assert 2 <= len(ticks) - 1 <= 6


def test_tick_labels_use_the_decimals_their_step_needs() -> None:
    assert _tick_labels(_nice_ticks(0.0, 7.3)) == ["0", "2", "4", "6", "8"]
    assert _tick_labels(_nice_ticks(-0.5, 0.5)) == ["-0.6", "-0.4", "-0.2", "0.0", "0.2",
                                                    "0.4", "0.6"]
