"""The reaching task's environment files: image, arm base and links, target, start, obstacles.

Format (one directive per line, ``#`` starts a comment, all lengths in image pixels,
y grows downwards as in a camera image)::

    format 1
    image 320 240            # width height
    base 160 228             # shoulder pivot x y
    links 70 55 40           # upper arm, forearm, hand lengths (optional; these are the default)
    target 231.4 80.2 5      # target centre x y, drawn radius
    start 30 30 30           # shoulder, elbow, wrist servo positions (0..59)
    steps 200                # step budget of one evaluation (motor commands)
    obstacle 100 60 140 120  # axis-aligned rectangle x0 y0 x1 y1 (any number of lines)

``format``, ``image``, ``base``, ``target`` and ``start`` are required; a directive given twice,
an unknown directive, a wrong count or a value out of range is an error naming the line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ._errors import WorldFileError

__all__ = [
    "DEFAULT_LINKS",
    "POSITIONS_PER_JOINT",
    "STEP_DEGREES",
    "Rect",
    "World",
    "find_world",
    "load_world",
    "parse_world",
]

POSITIONS_PER_JOINT = 60
"""Servo positions per joint (seed 000 section 2)."""
STEP_DEGREES = 3.0
"""Rotation of one servo step, degrees (seed 000 section 2)."""
DEFAULT_LINKS = (70.0, 55.0, 40.0)
"""Upper arm, forearm and hand lengths, pixels."""
WORLD_FORMAT = 1

SHIPPED_WORLDS_DIR = Path(__file__).resolve().parent / "worlds"
"""Where the shipped environments ``A.world`` .. ``E.world`` lie: package data of robot_agents,
installed with it. :func:`find_world` is the one place that looks there."""


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangular obstacle."""

    x0: float
    """Left edge, px."""
    y0: float
    """Top edge, px."""
    x1: float
    """Right edge, px."""
    y1: float
    """Bottom edge, px."""


@dataclass(frozen=True)
class World:
    """One reaching environment (seed 000 Figure 6)."""

    name: str
    """Environment name, e.g. ``A``."""
    width: int
    """Image width, px."""
    height: int
    """Image height, px."""
    base: tuple[float, float]
    """Shoulder pivot, px."""
    links: tuple[float, float, float]
    """Link lengths (upper arm, forearm, hand), px."""
    target: tuple[float, float]
    """Target centre, px."""
    target_radius: float
    """Drawn target radius, px (only for rendering)."""
    start: tuple[int, int, int]
    """Start servo positions, 0..59."""
    steps: int
    """Step budget of one evaluation, motor commands."""
    obstacles: tuple[Rect, ...]
    """Obstacles."""


_ARGC = {"format": 1, "image": 2, "base": 2, "links": 3, "target": 3, "start": 3,
         "steps": 1, "obstacle": 4}
_REQUIRED = ("format", "image", "base", "target", "start")


def parse_world(text: str, name: str = "world", path: str = "<string>") -> World:
    """Parse an environment file's text; errors name the offending line."""
    seen: dict[str, tuple[list[float], int]] = {}
    obstacles: list[Rect] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        key, args = words[0], words[1:]
        if key not in _ARGC:
            raise WorldFileError(path, number, f"unknown directive {key!r} "
                                 f"(known: {', '.join(_ARGC)})")
        if len(args) != _ARGC[key]:
            raise WorldFileError(path, number, f"{key!r} takes {_ARGC[key]} numbers, "
                                 f"got {len(args)}")
        values = _numbers(args, path, number)
        if key == "obstacle":
            obstacles.append(_rect(values, path, number))
        elif key in seen:
            raise WorldFileError(path, number, f"{key!r} given twice "
                                 f"(first on line {seen[key][1]})")
        else:
            seen[key] = (values, number)
    for key in _REQUIRED:
        if key not in seen:
            raise WorldFileError(path, 0, f"missing required directive {key!r}")
    return _build(seen, obstacles, name, path)


def _numbers(args: list[str], path: str, number: int) -> list[float]:
    try:
        values = [float(a) for a in args]
    except ValueError:
        raise WorldFileError(path, number, f"expected numbers, got {' '.join(args)!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise WorldFileError(path, number, "numbers must be finite")
    return values


def _rect(values: list[float], path: str, number: int) -> Rect:
    x0, y0, x1, y1 = values
    if x1 <= x0 or y1 <= y0:
        raise WorldFileError(path, number, "obstacle needs x0 < x1 and y0 < y1")
    return Rect(x0, y0, x1, y1)


def _build(seen: dict[str, tuple[list[float], int]], obstacles: list[Rect],
           name: str, path: str) -> World:
    def get(key: str) -> list[float]:
        return seen[key][0]

    def fail(key: str, reason: str) -> WorldFileError:
        return WorldFileError(path, seen[key][1], reason)

    if get("format")[0] != WORLD_FORMAT:
        raise fail("format", f"unsupported format {get('format')[0]:g}; this version reads "
                   f"format {WORLD_FORMAT}")
    width, height = get("image")
    if not (16 <= width <= 4096 and 16 <= height <= 4096 and width.is_integer()
            and height.is_integer()):
        raise fail("image", "image size must be whole pixels between 16 and 4096")
    links = tuple(get("links")) if "links" in seen else DEFAULT_LINKS
    if any(v <= 0 for v in links):
        raise fail("links", "link lengths must be positive")
    start = get("start")
    if not all(v.is_integer() and 0 <= v < POSITIONS_PER_JOINT for v in start):
        raise fail("start", f"start positions must be whole numbers 0..{POSITIONS_PER_JOINT - 1}")
    steps = get("steps")[0] if "steps" in seen else 200.0
    if not (steps.is_integer() and 1 <= steps <= 100_000):
        raise fail("steps", "steps must be a whole number between 1 and 100000")
    tx, ty, radius = get("target")
    if radius <= 0:
        raise fail("target", "target radius must be positive")
    bx, by = get("base")
    return World(name=name, width=int(width), height=int(height), base=(bx, by),
                 links=(links[0], links[1], links[2]), target=(tx, ty), target_radius=radius,
                 start=(int(start[0]), int(start[1]), int(start[2])), steps=int(steps),
                 obstacles=tuple(obstacles))


def find_world(name_or_path: str) -> Path:
    """Resolve ``A``..``E`` to the shipped example files, or return a path as given."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".world" or candidate.exists():
        return candidate
    shipped = SHIPPED_WORLDS_DIR / f"{name_or_path}.world"
    if shipped.exists():
        return shipped
    known = ", ".join(sorted(p.stem for p in SHIPPED_WORLDS_DIR.glob("*.world")))
    raise WorldFileError(name_or_path, 0, f"no such environment (shipped: {known}; "
                         "or give a path to a .world file)")


def load_world(name_or_path: str) -> World:
    """Load an environment by shipped name (``A``) or file path."""
    path = find_world(name_or_path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise WorldFileError(str(path), 0, f"cannot read: {exc.strerror}") from exc
    return parse_world(text, name=path.stem, path=str(path))
