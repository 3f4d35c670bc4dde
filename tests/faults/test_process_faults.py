"""kill -9 and SIGSTOP of fleet processes mid-run: the run completes, nothing lost or doubled."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from coordinator import ResultLog
from evofleet._processfleet import ProcessFleet
from schemas import Keys, Status, open_session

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
    tear_the_result_log(fleet.run_dir)
    time.sleep(0.5)  # down for a while: the workers' queries go unanswered
    fleet.start_coordinator(resume=True)
    summary = fleet.summary()
    assert summary["evaluations"] == BUDGET
    assert_nothing_lost_or_doubled(fleet, summary)


def tear_the_result_log(run_dir: Path) -> None:
    """Leave the result log as a crash in the middle of an append would: the first half of
    one more record (never acknowledged) after the complete ones."""
    log = ResultLog(run_dir)
    size = log.path.stat().st_size
    log.append([{"job_id": f"{run_dir.name}.0.999999", "program": ["Sp"], "fitness": 1.0,
                 "worker": "w0", "moves": 0}])
    log.close()
    os.truncate(log.path, (size + log.path.stat().st_size) // 2)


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
        # Stopped, w0 keeps its session and its liveliness token (zenoh drops a silent link
        # only after its 10 s lease): its jobs come back because their 1.5 s leases end.
        taken_back = wait_until(fleet, lambda s: s.leased == 0 and s.requeued >= 1)
        assert worker_is_alive(fleet, "w0"), "the token went first: no lease ran out"
        fleet.start_worker("w1")
        fleet.signal("w0", signal.SIGCONT)
        summary = fleet.summary()
        assert summary["evaluations"] == BUDGET
        assert summary["requeued"] >= taken_back.requeued
        assert_nothing_lost_or_doubled(fleet, summary)
    finally:
        fleet.close()


def wait_until(fleet: ProcessFleet, ready: Callable[[Status], bool],
               timeout: float = 20.0) -> Status:
    """The run's first status that is ``ready``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = fleet.status()
        if status is not None and ready(status):
            return status
        time.sleep(0.05)
    raise AssertionError(f"no status of {fleet.run} was ready within {timeout} s")


def worker_is_alive(fleet: ProcessFleet, worker: str) -> bool:
    """The liveliness token of ``worker`` is present."""
    with open_session("client", connect=[fleet.endpoint]) as session:
        replies = session.liveliness().get(Keys().worker(fleet.run, worker), timeout=2.0)
        return any(reply.ok is not None for reply in replies)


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
