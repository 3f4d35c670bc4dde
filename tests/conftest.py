"""Settings for the whole test session."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

# Collision grids go to a cache of this session's own (inherited by the fleets the tests
# start): the user's cache is neither read nor written, and each grid is classified once.
_GRID_CACHE = tempfile.mkdtemp(prefix="evofleet-test-cache-")
os.environ["EVOFLEET_CACHE_DIR"] = _GRID_CACHE
atexit.register(shutil.rmtree, _GRID_CACHE, ignore_errors=True)
