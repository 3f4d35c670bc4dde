"""Collision grids kept on disk between processes and runs.

A grid is a pure function of a world's geometry (image, base, links, target, obstacles) and of
the classification's constants, so it is classified once per machine and loaded afterwards:
half a millisecond against 8-46 ms, in every worker of every run on the same environment.

The cache directory is ``$EVOFLEET_CACHE_DIR`` when set (empty: no cache), else
``$XDG_CACHE_HOME/evofleet`` or ``~/.cache/evofleet``. A file is written to a temporary name
and renamed, so concurrent workers never read half a grid; a file that is unreadable, of the
wrong shape or with codes out of range is classified again and replaced. A cache that cannot
be written (a read-only home) costs only the classification.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

from ._grid import GRID_MARGIN, UNDECIDED, CollisionGrid, classify_grid
from ._world import POSITIONS_PER_JOINT, STEP_DEGREES, World

__all__ = ["CACHE_ENV", "GRID_FORMAT", "cache_dir", "cached_grid", "load_cached_grid"]

CACHE_ENV = "EVOFLEET_CACHE_DIR"
"""Environment variable naming the cache directory (empty: no cache)."""
GRID_FORMAT = 1
"""Version of the classification: a change to what :func:`classify_grid` answers bumps it."""

log = logging.getLogger(__name__)
_SIZE = POSITIONS_PER_JOINT ** 3


def cache_dir() -> Path | None:
    """Where grids are kept, or None when the cache is off."""
    chosen = os.environ.get(CACHE_ENV)
    if chosen is not None:
        return Path(chosen) if chosen else None
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "evofleet"


def load_cached_grid(world: World, link_radius: float) -> CollisionGrid | None:
    """The grid of ``world`` if it is in the cache and sound, else None."""
    path = _grid_path(world, link_radius)
    if path is None or not path.is_file():
        return None
    try:
        codes = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        log.warning("collision grid %s is unreadable (%s); classifying again", path, exc)
        return None
    if codes.shape != (2, _SIZE) or codes.dtype != np.int8 or codes.min() < 0 \
            or codes.max() > UNDECIDED:
        log.warning("collision grid %s is not a grid of this version; classifying again", path)
        return None
    return CollisionGrid(hit=codes[0], see=codes[1])


def cached_grid(world: World, link_radius: float) -> CollisionGrid:
    """The grid of ``world``: loaded from the cache, or classified and then kept there."""
    grid = load_cached_grid(world, link_radius)
    if grid is None:
        grid = classify_grid(world, link_radius)
        _store(grid, _grid_path(world, link_radius))
    return grid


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
    return directory / f"grid-{digest}.npy"


def _store(grid: CollisionGrid, path: Path | None) -> None:
    if path is None:
        return
    temporary: str | None = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=".grid-", suffix=".npy",
                                         delete=False) as out:
            temporary = out.name
            np.save(out, np.stack([grid.hit, grid.see]))
        os.replace(temporary, path)
    except OSError as exc:
        log.info("collision grid not kept in %s: %s", path.parent, exc)
        if temporary is not None:
            Path(temporary).unlink(missing_ok=True)
