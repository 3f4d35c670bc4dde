"""kill -9 and SIGSTOP of fleet processes mid-run: the run completes, nothing lost or doubled."""

from __future__ import annotations

import signal
import time

import pytest

from .conftest import Fleet

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]


def _start(fleet: Fleet) -> None:
    fleet.start_router()
    fleet.start_coordinator()
    fleet.start_worker("w0")
    fleet.start_worker("w1")


def test_worker_killed_mid_evaluation(fleet: Fleet) -> None:
    _start(fleet)
    fleet.wait_evaluations(80)
    fleet.signal("w0", signal.SIGKILL)
    summary = fleet.summary()
    assert summary["evaluations"] == 400
    fleet.check_ledger(summary)


def test_coordinator_killed_then_resumed(fleet: Fleet) -> None:
    _start(fleet)
    fleet.wait_evaluations(120)
    fleet.signal("coordinator", signal.SIGKILL)
    time.sleep(0.5)
    fleet.start_coordinator(resume=True)
    summary = fleet.summary()
    assert summary["evaluations"] == 400
    fleet.check_ledger(summary)


def test_router_killed_then_restarted(fleet: Fleet) -> None:
    _start(fleet)
    fleet.wait_evaluations(80)
    fleet.signal("router", signal.SIGKILL)
    time.sleep(1.0)
    fleet.start_router()
    summary = fleet.summary()
    assert summary["evaluations"] == 400
    fleet.check_ledger(summary)


def test_stopped_worker_loses_its_leases_then_continues(tmp_path) -> None:  # type: ignore[no-untyped-def]
    fleet = Fleet(tmp_path, lease_s=1.5)
    try:
        _start(fleet)
        fleet.wait_evaluations(60)
        fleet.signal("w0", signal.SIGSTOP)
        time.sleep(4.0)
        fleet.signal("w0", signal.SIGCONT)
        summary = fleet.summary()
        assert summary["evaluations"] == 400
        assert summary["requeued"] >= 1
        fleet.check_ledger(summary)
    finally:
        fleet.close()
