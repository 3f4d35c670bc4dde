"""The collision grid's codes as bytes, and the cache that keeps them between processes and runs.

A grid is a pure function of a world's geometry (image, base, links, target, obstacles) and of
the classification's constants, so it is classified once per machine (:mod:`._grid`, numpy,
8-46 ms) and read afterwards: a fraction of a millisecond, and no numpy import, in every
worker of every run on the same environment. A geometry reads its codes as bytes (indexing
bytes gives a plain int, faster than numpy), so this module needs no numpy at all.

The cache directory is ``$EVOFLEET_CACHE_DIR`` when set (empty: no cache), else
``$XDG_CACHE_HOME/evofleet`` or ``~/.cache/evofleet``. A file is written to a temporary name
and renamed, so concurrent workers never read half a grid; a file that is unreadable, of the
wrong size or with codes out of range is classified again and replaced. A cache that cannot
be written (a read-only home) costs only the classification.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from pathlib import Path

from ._world import POSITIONS_PER_JOINT, STEP_DEGREES, World

__all__ = [
    "CACHE_ENV",
    "GRID_FORMAT",
    "GRID_MARGIN",
    "NO",
    "UNDECIDED",
    "YES",
    "GridCodes",
    "cache_dir",
    "grid_codes",
    "load_cached_codes",
]

NO = 0
"""Code of a decided False."""
YES = 1
"""Code of a decided True."""
UNDECIDED = 2
"""Code of a configuration too close to a boundary to decide without the exact query."""
GRID_MARGIN = 1e-6
"""Distance from a boundary below which a configuration is left undecided, px."""
CACHE_ENV = "EVOFLEET_CACHE_DIR"
"""Environment variable naming the cache directory (empty: no cache)."""
GRID_FORMAT = 1
"""Version of the classification: a change to what :func:`classify_grid` answers bumps it."""

GridCodes = tuple[bytes, bytes]
"""The hit and sight codes of every configuration, one byte each, by ``config_index``."""

log = logging.getLogger(__name__)
_SIZE = POSITIONS_PER_JOINT ** 3
_HEADER = f"evofleet-grid {GRID_FORMAT} {_SIZE}\n".encode()
_CODES = bytes((NO, YES, UNDECIDED))


def cache_dir() -> Path | None:
    """Where grids are kept, or None when the cache is off."""
    chosen = os.environ.get(CACHE_ENV)
    if chosen is not None:
        return Path(chosen) if chosen else None
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "evofleet"


def load_cached_codes(world: World, link_radius: float) -> GridCodes | None:
    """The codes of ``world``'s grid if they are in the cache and sound, else None."""
    return _load(_grid_path(world, link_radius))


def grid_codes(world: World, link_radius: float) -> GridCodes:
    """The codes of ``world``'s grid: from the cache, or classified and then kept there."""
    path = _grid_path(world, link_radius)
    codes = _load(path)
    if codes is None:
        from ._grid import classify_grid  # numpy: imported only when a grid is classified

        grid = classify_grid(world, link_radius)
        codes = grid.hit.tobytes(), grid.see.tobytes()
        _store(codes, path)
    return codes


def _load(path: Path | None) -> GridCodes | None:
    if path is None:
        return None
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        log.warning("collision grid %s is unreadable (%s); classifying again", path, exc)
        return None
    codes = data[len(_HEADER):]
    # translate() deleting every valid code leaves nothing of a sound grid, at C speed.
    if not data.startswith(_HEADER) or len(codes) != 2 * _SIZE or codes.translate(None, _CODES):
        log.warning("collision grid %s is damaged or of another version; classifying again",
                    path)
        return None
    return codes[:_SIZE], codes[_SIZE:]


def _grid_path(world: World, link_radius: float) -> Path | None:
    directory = cache_dir()
    if directory is None:
        return None
    # Only what the classification reads: a world renamed or given another start or step
    # budget shares its grid.
    geometry = (GRID_FORMAT, POSITIONS_PER_JOINT, STEP_DEGREES, GRID_MARGIN, link_radius,
                world.width, world.height, world.base, world.links, world.target,
                tuple((r.x0, r.y0, r.x1, r.y1) for r in world.obstacles))
    digest = hashlib.sha256(repr(geometry).encode()).hexdigest()[:24]
    return directory / f"grid-{digest}.bin"


def _store(codes: GridCodes, path: Path | None) -> None:
    if path is None:
        return
    temporary: str | None = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=".grid-", delete=False) as out:
            temporary = out.name
            out.write(_HEADER + codes[0] + codes[1])
        os.replace(temporary, path)
    except OSError as exc:
        log.info("collision grid not kept in %s: %s", path.parent, exc)
        if temporary is not None:
            Path(temporary).unlink(missing_ok=True)
