"""Helpers of the coordinator's tests."""

from __future__ import annotations

import numpy as np

from coordinator import Draws


def scripted(n: int, *indices: int) -> Draws:
    """Draws that name ``indices`` of a population of ``n``, in this order (then random)."""
    return Draws(np.random.default_rng(0), [(index + 0.5) / n for index in indices])
