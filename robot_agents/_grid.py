"""Collision and sight of all ``60**3`` arm configurations at once, decided with numpy.

For every configuration the grid holds two tri-state codes: whether the arm *hits* (a mark
outside the image, or a link, a segment of radius ``LINK_RADIUS``, overlapping an obstacle)
and whether the end effector *sees* the target (the radius-0 segment to the target centre
crosses no obstacle). A code is decided only when the geometry is clear of the boundary by
``margin`` px; near a boundary, where rounding (numpy's cosine may differ from ``math.cos`` in
the last bit) or pymunk's own tolerances could tip the answer either way, it is
:data:`UNDECIDED`, and the caller asks pymunk. So a decided code always equals pymunk's answer.

The upper arm depends on the shoulder only and the forearm on shoulder and elbow: each link is
classified once for all the configurations that share it, and broadcast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ._gridcache import GRID_MARGIN, NO, UNDECIDED, YES, GridCodes
from ._world import POSITIONS_PER_JOINT, STEP_DEGREES, World

__all__ = ["CollisionGrid", "classify_grid"]

N = POSITIONS_PER_JOINT


@dataclass(frozen=True)
class CollisionGrid:
    """Tri-state codes (:data:`NO`, :data:`YES`, :data:`UNDECIDED`) by ``config_index``."""

    NO: ClassVar[int] = NO
    YES: ClassVar[int] = YES
    UNDECIDED: ClassVar[int] = UNDECIDED
    hit: np.ndarray
    """int8, shape (216000,): the arm hits an obstacle or leaves the image."""
    see: np.ndarray
    """int8, shape (216000,): the end effector sees the target centre."""

    @classmethod
    def of_codes(cls, codes: GridCodes) -> CollisionGrid:
        """Read-only views of the codes' bytes (no copy)."""
        hit, see = codes
        return cls(hit=np.frombuffer(hit, dtype=np.int8), see=np.frombuffer(see, dtype=np.int8))

    def undecided(self) -> np.ndarray:
        """Flat indices of the configurations with either code undecided."""
        return np.flatnonzero((self.hit == UNDECIDED) | (self.see == UNDECIDED))


class _Tri:
    """A tri-state array as two masks: decided True, decided False (neither: undecided)."""

    def __init__(self, yes: np.ndarray, no: np.ndarray) -> None:
        self.yes, self.no = yes, no

    def __or__(self, other: _Tri) -> _Tri:
        # True as soon as one part is surely True; False only when every part is surely False.
        return _Tri(self.yes | other.yes, self.no & other.no)

    def __invert__(self) -> _Tri:
        return _Tri(self.no, self.yes)

    def codes(self) -> np.ndarray:
        code = np.full(np.broadcast_shapes(self.yes.shape, self.no.shape), UNDECIDED, np.int8)
        code[np.broadcast_to(self.no, code.shape)] = NO
        code[np.broadcast_to(self.yes, code.shape)] = YES
        return code


def classify_grid(world: World, link_radius: float,
                  margin: float = GRID_MARGIN) -> CollisionGrid:
    """Classify every configuration of the arm in ``world`` (see the module docstring)."""
    (x1, y1), (x2, y2), (x3, y3) = _marks(world)
    bx, by = world.base
    base = np.array(bx), np.array(by)
    out = _outside(world, base, margin)
    for xs, ys in ((x1, y1), (x2, y2), (x3, y3)):
        out = out | _outside(world, (xs, ys), margin)
    boxes = [(r.x0, r.y0, r.x1, r.y1) for r in world.obstacles]
    hit = out | _meets(boxes, base, (x1, y1), link_radius, margin)
    hit = hit | _meets(boxes, (x1, y1), (x2, y2), link_radius, margin)
    hit = hit | _meets(boxes, (x2, y2), (x3, y3), link_radius, margin)
    tx, ty = world.target
    see = ~_meets(boxes, (x3, y3), (np.array(tx), np.array(ty)), 0.0, margin)
    return CollisionGrid(hit=_flat(hit.codes()), see=_flat(see.codes()))


def _flat(codes: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(codes, (N, N, N))).ravel()


Points = tuple[np.ndarray, np.ndarray]


def _marks(world: World) -> tuple[Points, Points, Points]:
    """Elbow (60, 1, 1), wrist (60, 60, 1) and end effector (60, 60, 60) positions, px.

    These may differ from :meth:`ArmGeometry.points` in the last bits (numpy's cosine, the
    addition formulas), far below the classification's margin; the exact ones
    (:func:`robot_agents.joint_marks`, one ``math.cos`` per angle) take twenty times as long.
    """
    steps = np.array([math.radians(-STEP_DEGREES * (p - 30)) for p in range(N)])
    a0 = np.array([math.radians(180.0 - STEP_DEGREES * p) for p in range(N)])[:, None, None]
    a1 = a0 + steps[None, :, None]
    (bx, by), (l0, l1, l2) = world.base, world.links
    cos1, sin1 = np.cos(a1), np.sin(a1)
    # The hand's angle is a1 + step: its cosine and sine by the addition formulas, far cheaper
    # than 216,000 cosines and within the margin of them.
    cos_step, sin_step = np.cos(steps)[None, None, :], np.sin(steps)[None, None, :]
    cos2 = cos1 * cos_step - sin1 * sin_step
    sin2 = sin1 * cos_step + cos1 * sin_step
    x1, y1 = bx + l0 * np.cos(a0), by - l0 * np.sin(a0)
    x2, y2 = x1 + l1 * cos1, y1 - l1 * sin1
    x3, y3 = x2 + l2 * cos2, y2 - l2 * sin2
    return (x1, y1), (x2, y2), (x3, y3)


def _outside(world: World, mark: Points, margin: float) -> _Tri:
    """A mark leaves the image (which is ``0 <= x < width``, ``0 <= y < height``)."""
    x, y = mark
    w, h = world.width, world.height
    yes = (x < -margin) | (x > w + margin) | (y < -margin) | (y > h + margin)
    no = (x > margin) & (x < w - margin) & (y > margin) & (y < h - margin)
    return _Tri(yes, no)


def _meets(boxes: list[tuple[float, float, float, float]], a: Points, b: Points,
           radius: float, margin: float) -> _Tri:
    """The segments ``a-b`` of ``radius`` overlap one of the rectangles ``boxes``."""
    shape = np.broadcast_shapes(a[0].shape, b[0].shape)
    ax, ay, bx, by = (np.broadcast_to(v, shape).ravel() for v in (*a, *b))
    yes = np.zeros(ax.shape, dtype=bool)
    no = np.ones(ax.shape, dtype=bool)
    if not boxes:
        return _Tri(yes.reshape(shape), no.reshape(shape))
    left, right = np.minimum(ax, bx), np.maximum(ax, bx)
    top, bottom = np.minimum(ay, by), np.maximum(ay, by)
    pad = radius + 2 * margin
    for box in boxes:
        x0, y0, x1, y1 = box
        # Farther than the pad from the box in x or y: surely clear, as a box is.
        near = np.flatnonzero((left <= x1 + pad) & (right >= x0 - pad) & (top <= y1 + pad)
                              & (bottom >= y0 - pad))
        if near.size:
            box_yes, box_no = _segment_box(ax[near], ay[near], bx[near], by[near], box, radius,
                                           margin)
            yes[near] |= box_yes
            no[near] &= box_no
    return _Tri(yes.reshape(shape), no.reshape(shape))


def _boxes_overlap(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray,
                   box: tuple[float, float, float, float], pad: float) -> np.ndarray:
    """The segments' bounding boxes overlap ``box`` grown by ``pad``."""
    x0, y0, x1, y1 = box
    return ((np.minimum(ax, bx) <= x1 + pad) & (np.maximum(ax, bx) >= x0 - pad)
            & (np.minimum(ay, by) <= y1 + pad) & (np.maximum(ay, by) >= y0 - pad))


def _segment_box(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray,
                 box: tuple[float, float, float, float], radius: float,
                 margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Surely overlapping, surely clear: segments of ``radius`` against one rectangle."""
    x0, y0, x1, y1 = box
    grown = (x0 - margin, y0 - margin, x1 + margin, y1 + margin)
    shrunk = (x0 + margin, y0 + margin, x1 - margin, y1 - margin)
    touching = _crosses(ax, ay, bx, by, grown)
    yes = (_crosses(ax, ay, bx, by, shrunk) if shrunk[0] < shrunk[2] and shrunk[1] < shrunk[3]
           else np.zeros(ax.shape, dtype=bool))
    # A segment that misses the grown rectangle is more than the margin away from it.
    no = ~touching
    if radius > 0.0:
        apart = np.flatnonzero(no)
        distance = _distance_apart(ax[apart], ay[apart], bx[apart], by[apart], box)
        no[apart] = distance > radius + margin
        close = np.concatenate([apart[distance < radius - margin],
                                np.flatnonzero(touching & ~yes)])
        yes[close] = True
    return yes, no


def _crosses(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray,
             box: tuple[float, float, float, float]) -> np.ndarray:
    """The segments meet the closed rectangle ``box`` (separating axes: x, y, the normal)."""
    x0, y0, x1, y1 = box
    overlap = _boxes_overlap(ax, ay, bx, by, box, 0.0)
    # Which side of the segment's line each corner lies on, dx * (cy - ay) - dy * (cx - ax):
    # its least and greatest over the four corners, taken term by term.
    dx, dy = bx - ax, by - ay
    along_y0, along_y1 = dx * y0, dx * y1
    along_x0, along_x1 = dy * x0, dy * x1
    offset = dx * ay - dy * ax
    low = np.minimum(along_y0, along_y1) - np.maximum(along_x0, along_x1) - offset
    high = np.maximum(along_y0, along_y1) - np.minimum(along_x0, along_x1) - offset
    return overlap & (low <= 0.0) & (high >= 0.0)


def _distance_apart(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray,
                    box: tuple[float, float, float, float]) -> np.ndarray:
    """Distance between segments and a rectangle they do not cross, px.

    Two disjoint convex shapes are nearest at a vertex of one of them: an end of the segment
    against the rectangle, or a corner of the rectangle against the segment.
    """
    x0, y0, x1, y1 = box
    nearest = np.minimum(_point_box(ax, ay, box), _point_box(bx, by, box))
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    safe = np.where(length2 > 0.0, length2, 1.0)
    for cx, cy in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
        t = np.clip(((cx - ax) * dx + (cy - ay) * dy) / safe, 0.0, 1.0)
        t = np.where(length2 > 0.0, t, 0.0)
        nearest = np.minimum(nearest, np.hypot(ax + t * dx - cx, ay + t * dy - cy))
    return nearest


def _point_box(px: np.ndarray, py: np.ndarray,
               box: tuple[float, float, float, float]) -> np.ndarray:
    x0, y0, x1, y1 = box
    gap_x = np.maximum(np.maximum(x0 - px, px - x1), 0.0)
    gap_y = np.maximum(np.maximum(y0 - py, py - y1), 0.0)
    return np.hypot(gap_x, gap_y)
