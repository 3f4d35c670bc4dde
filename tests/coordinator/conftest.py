"""Fixtures and helpers of the coordinator's tests."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from coordinator import Draws
from schemas import free_endpoint, open_session


@pytest.fixture(scope="module")
def session() -> Iterator[Any]:
    """A session for a service whose handlers the tests drive directly (it only holds it)."""
    with open_session("peer", listen=[free_endpoint()]) as opened:
        yield opened


def scripted(n: int, *indices: int) -> Draws:
    """Draws that name ``indices`` of a population of ``n``, in this order (then random)."""
    return Draws(np.random.default_rng(0), [(index + 0.5) / n for index in indices])
