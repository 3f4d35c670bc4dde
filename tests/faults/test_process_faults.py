"""kill -9 and SIGSTOP of fleet processes mid-run: the run completes, nothing lost or doubled."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

from evofleet._processfleet import ProcessFleet

from .conftest import assert_nothing_lost_or_doubled

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]
BUDGET = 400


def test_worker_killed_mid_evaluation(fleet: ProcessFleet) -> None:
    fleet.start_all()
    fleet.wait_evaluations(80)
    fleet.signal("w0", signal.SIGKILL)
    summary = fleet.summary()
    assert summary["evaluations"] == BUDGET
    assert_nothing_lost_or_doubled(fleet, summary)


def test_coordinator_killed_then_resumed(fleet: ProcessFleet) -> None:
    fleet.start_all()
    fleet.wait_evaluations(120)
    fleet.signal("coordinator", signal.SIGKILL)
    time.sleep(0.5)
    fleet.start_coordinator(resume=True)
    summary = fleet.summary()
    assert summary["evaluations"] == BUDGET
    assert_nothing_lost_or_doubled(fleet, summary)


def test_router_killed_then_restarted(fleet: ProcessFleet) -> None:
    fleet.start_all()
    fleet.wait_evaluations(80)
    fleet.signal("router", signal.SIGKILL)
    time.sleep(1.0)
    fleet.start_router()
    summary = fleet.summary()
    assert summary["evaluations"] == BUDGET
    assert_nothing_lost_or_doubled(fleet, summary)


def test_stopped_worker_loses_its_leases_then_continues(tmp_path: Path) -> None:
    fleet = ProcessFleet(tmp_path, lease_s=1.5)
    try:
        fleet.start_router()
        fleet.start_coordinator()
        fleet.start_worker("w0")
        fleet.wait_evaluations(60)
        fleet.stop_while_holding_leases("w0")
        fleet.start_worker("w1")
        time.sleep(4.0)
        fleet.signal("w0", signal.SIGCONT)
        summary = fleet.summary()
        assert summary["evaluations"] == BUDGET
        assert summary["requeued"] >= 1
        assert_nothing_lost_or_doubled(fleet, summary)
    finally:
        fleet.close()



def test_memo_store_killed_then_restarted_during_an_online_run(tmp_path: Path) -> None:
    fleet = ProcessFleet(tmp_path, steps=150, budget=240)
    try:
        fleet.start_router()
        fleet.start_memo()
        fleet.start_coordinator()
        for name in ("w0", "w1"):
            fleet.start_worker(name, *fleet.memo_worker_args(name))
        fleet.wait_evaluations(80)
        fleet.signal("memo", signal.SIGKILL)
        time.sleep(1.0)
        fleet.start_memo()
        summary = fleet.summary()
        assert summary["evaluations"] == 240
        assert_nothing_lost_or_doubled(fleet, summary)
        for name in ("w0", "w1"):
            fleet.procs[name].wait(60)
        totals = fleet.memo_stats()["totals"]
        # Every physical and sync move made one observation; all reached the store once.
        assert totals["observations"] == totals["physical_moves"] + totals["sync_moves"] > 0
        assert totals["hits"] + totals["misses"] == totals["lookups"]
    finally:
        fleet.close()
