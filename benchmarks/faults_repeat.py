"""Repeat each process fault N times on a loopback fleet and count what survived.

    python benchmarks/faults_repeat.py --json [--repeats 10] [--faults worker,coordinator,...]

One JSON line per fault: faults injected, runs completed, evaluations lost, inserted twice.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from evofleet._processfleet import ProcessFleet


def kill_worker(fleet: ProcessFleet) -> None:
    fleet.wait_evaluations(80)
    fleet.signal("w0", signal.SIGKILL)


def kill_coordinator(fleet: ProcessFleet) -> None:
    fleet.wait_evaluations(120)
    fleet.signal("coordinator", signal.SIGKILL)
    time.sleep(0.5)
    fleet.start_coordinator(resume=True)


def kill_router(fleet: ProcessFleet) -> None:
    fleet.wait_evaluations(80)
    fleet.signal("router", signal.SIGKILL)
    time.sleep(1.0)
    fleet.start_router()


def stop_worker(fleet: ProcessFleet) -> None:
    fleet.wait_evaluations(60)
    fleet.stop_while_holding_leases("w0")
    fleet.start_worker("w1")
    time.sleep(4.0)
    fleet.signal("w0", signal.SIGCONT)


def kill_memo(fleet: ProcessFleet) -> None:
    fleet.wait_evaluations(80)
    fleet.signal("memo", signal.SIGKILL)
    time.sleep(1.0)
    fleet.start_memo()


FAULTS: dict[str, tuple[Callable[[ProcessFleet], None], float, int]] = {
    "worker_kill9": (kill_worker, 30.0, 2),
    "coordinator_kill9_resume": (kill_coordinator, 30.0, 2),
    "router_kill9_restart": (kill_router, 30.0, 2),
    "worker_sigstop_past_lease": (stop_worker, 1.5, 1),
    "memo_kill9_restart_online": (kill_memo, 30.0, 2),
}
"""fault -> (injection, lease s, workers started before it)"""


def _start(fleet: ProcessFleet, workers: int, online: bool) -> None:
    if not online:
        fleet.start_all(workers)
        return
    fleet.start_router()
    fleet.start_memo()
    fleet.start_coordinator()
    for index in range(workers):
        fleet.start_worker(f"w{index}", *fleet.memo_worker_args(f"w{index}"))


def _observations_lost(fleet: ProcessFleet, workers: int) -> int:
    """Each physical or sync move made one observation; the store must hold each once."""
    for index in range(workers):
        fleet.procs[f"w{index}"].wait(60)
    totals = fleet.memo_stats()["totals"]
    return int(totals["physical_moves"] + totals["sync_moves"] - totals["observations"])


def repeat(name: str, times: int, budget: int) -> dict[str, object]:
    inject, lease_s, workers = FAULTS[name]
    completed = lost = doubled = injected = observations_lost = 0
    failures: list[str] = []
    for _ in range(times):
        with tempfile.TemporaryDirectory() as tmp:
            online = name.endswith("online")
            fleet = ProcessFleet(Path(tmp), budget=budget, lease_s=lease_s,
                                 steps=150 if online else 3000)
            try:
                _start(fleet, workers, online)
                inject(fleet)
                injected += 1
                summary = fleet.summary()
                counts = fleet.ledger_counts(summary)
                if online:
                    observations_lost += _observations_lost(fleet, workers)
                completed += summary["evaluations"] == budget
                lost += counts["lost"] + (budget - counts["completed"])
                doubled += counts["inserted_twice"]
            except (RuntimeError, TimeoutError) as exc:
                failures.append(str(exc)[:200])
            finally:
                fleet.close()
    return {"fault": name, "repeats": times, "faults_injected": injected,
            "runs_completed": completed, "evaluations_lost": lost, "inserted_twice": doubled,
            "observations_lost": observations_lost if name.endswith("online") else None,
            "failures": failures}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--budget", type=int, default=400, help="evaluations per run")
    parser.add_argument("--faults", default=",".join(FAULTS), help="comma-separated subset")
    parser.add_argument("--json", action="store_true", help="JSON lines (the default)")
    args = parser.parse_args()
    rows = [repeat(name, args.repeats, args.budget) for name in args.faults.split(",")]
    for row in rows:
        print(json.dumps(row), flush=True)
    return 0 if all(r["runs_completed"] == r["repeats"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
