"""The faulted fleet: every component a process of its own, the router included."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from evofleet._processfleet import ProcessFleet


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[ProcessFleet]:
    instance = ProcessFleet(tmp_path)
    yield instance
    instance.close()


def assert_nothing_lost_or_doubled(fleet: ProcessFleet, summary: dict[str, object]) -> None:
    counts = fleet.ledger_counts(summary)  # type: ignore[arg-type]
    assert counts["strategy_evaluations"] == counts["completed"] == counts["evaluations"], counts
    assert counts["inserted_twice"] == 0, counts
    assert counts["lost"] == 0, counts
