"""A coordinator and workers over a real zenoh router on loopback."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any

import msgpack
import pytest

from coordinator import read_checkpoint
from schemas import ErrorReply, Keys, Result, ResultBatch

from .conftest import HARD_WORLD, Processes, read_records, run_status, wait_for, write_run_file

pytestmark = pytest.mark.integration


def _finish(procs: Processes, coordinator: Any, timeout: float = 120.0,
            name: str = "coordinator") -> dict[str, Any]:
    """Wait for a coordinator started with --json and return its summary line."""
    coordinator.wait(timeout)
    output = (procs.tmp / f"{name}.out").read_text()
    assert coordinator.returncode == 0, output
    return json.loads(output.strip().splitlines()[-1])


def test_coordinator_and_two_workers_solve_environment_a(procs: Processes) -> None:
    runs = procs.tmp / "runs"
    coordinator = procs.start("coordinator", "coordinator", "--env", "A", "--seed", "1",
                              "--run", "solve-a", "--runs-dir", str(runs), "--json")
    for index in range(2):
        procs.start(f"w{index}", "worker", "--robot", "sim", "--run", "solve-a",
                    "--id", f"w{index}")
    summary = _finish(procs, coordinator)
    assert summary["solved"] is True
    assert summary["best_fitness"] == 1000.0
    run_dir = runs / "solve-a"
    assert (run_dir / "fitness_curve.png").stat().st_size > 1000
    assert (run_dir / "best_program.txt").read_text().strip() == summary["best_program"]
    assert json.loads((run_dir / "summary.json").read_text())["evaluations"] == \
        summary["evaluations"]


def test_malformed_requests_get_error_replies_and_change_nothing(procs: Processes,
                                                                 client: Any) -> None:
    world = procs.tmp / "hard.world"
    world.write_text(HARD_WORLD.format(steps=200))
    run_file = write_run_file(procs.tmp / "run.toml", world, population=20, budget=10_000)
    procs.start("coordinator", "coordinator", "--config", str(run_file), "--run", "bad-input",
                "--runs-dir", str(procs.tmp / "runs"))
    wait_for(lambda: run_status(client, "bad-input"), 20, "the coordinator")
    before = run_status(client, "bad-input")
    wrong_version = msgpack.packb({"v": [9, 0], "type": "job_request", "worker": "x"})
    bad_result = ResultBatch(worker="x", results=(Result("nope", ("Sp",), 1.0),)).encode()
    cases = {
        "jobs": [b"\x00garbage", wrong_version, msgpack.packb({"v": [1, 0]}),
                 msgpack.packb({"v": [1, 0], "type": "job_request", "worker": "a b"}),
                 bad_result],
        "results": [b"", msgpack.packb([1, 2, 3]),
                    msgpack.packb({"v": [1, 0], "type": "result_batch", "worker": "x",
                                   "results": [{"job_id": "j", "program": ["IF"],
                                                "fitness": 1.0}]})],
    }
    reasons = []
    for verb, payloads in cases.items():
        for payload in payloads:
            replies = list(client.get(f"evofleet/bad-input/{verb}", payload=payload,
                                      timeout=5.0))
            assert len(replies) == 1 and replies[0].err is not None
            error = ErrorReply.decode(replies[0].err.payload.to_bytes())
            assert error.reason
            reasons.append(error.reason)
    assert any("version" in r for r in reasons)
    assert any("incomplete" in r for r in reasons)
    after = run_status(client, "bad-input")
    assert before is not None and after is not None
    assert after.rejected == before.rejected + sum(len(p) for p in cases.values())
    assert (after.evaluations, after.leased, after.queued) == \
        (before.evaluations, before.leased, before.queued)


def test_killed_worker_jobs_are_redone(procs: Processes, client: Any) -> None:
    world = procs.tmp / "slow.world"
    world.write_text(HARD_WORLD.format(steps=30_000))
    run_file = write_run_file(procs.tmp / "run.toml", world, population=30, budget=150,
                              grace_s=0.5)
    coordinator = procs.start("coordinator", "coordinator", "--config", str(run_file),
                              "--run", "kill-worker", "--runs-dir", str(procs.tmp / "runs"),
                              "--json")
    doomed = procs.start("doomed", "worker", "--run", "kill-worker", "--id", "doomed",
                         "--batch", "16", "--record", str(procs.tmp / "doomed.jsonl"))
    held = _freeze_holding_leases(procs, doomed, client, "kill-worker", "doomed")
    procs.kill(doomed)
    # Its token gone, its jobs come back after the grace (0.5 s), long before their lease
    # would end (30 s), and before another worker is there to take them.
    wait_for(lambda: (s := run_status(client, "kill-worker")) and s.leased == 0, 20,
             "the killed worker's jobs to be taken back")
    records = [procs.tmp / "doomed.jsonl", procs.tmp / "good.jsonl"]
    procs.start("good", "worker", "--run", "kill-worker", "--id", "good", "--batch", "4",
                "--record", str(records[1]))
    summary = _finish(procs, coordinator, timeout=180)
    assert summary["stop_reason"] == "budget"
    assert summary["requeued"] >= held
    _assert_ledger_matches_records(procs.tmp / "runs" / "kill-worker", records, summary)


def _freeze_holding_leases(procs: Processes, worker: Any, client: Any, run: str,
                           worker_id: str) -> int:
    """SIGSTOP the (only) worker at a moment it holds leases; returns how many it holds.

    The worker declares its liveliness token once its first batch is in: frozen before that,
    the coordinator could not tell it was gone, and its jobs would come back only at the end
    of their lease.
    """
    token = Keys().worker(run, worker_id)
    wait_for(lambda: any(r.ok is not None for r in client.liveliness().get(token, timeout=2.0)),
             30, f"the liveliness token of {worker_id}")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        procs.kill(worker, signal.SIGSTOP)
        time.sleep(0.3)  # a result batch sent just before the stop is settled by now
        status = run_status(client, run)
        if status is not None and status.leased > 0:
            return status.leased
        procs.kill(worker, signal.SIGCONT)
        time.sleep(0.05)
    raise AssertionError("the worker never held a lease")


def test_coordinator_killed_and_resumed_counts_nothing_twice(procs: Processes,
                                                              client: Any) -> None:
    world = procs.tmp / "hard.world"
    world.write_text(HARD_WORLD.format(steps=3000))
    run_file = write_run_file(procs.tmp / "run.toml", world, population=40, budget=400)
    run_dir = procs.tmp / "runs" / "resume-me"
    first = procs.start("coordinator", "coordinator", "--config", str(run_file),
                        "--run", "resume-me", "--runs-dir", str(procs.tmp / "runs"))
    records = [procs.tmp / f"w{i}.jsonl" for i in range(2)]
    for index in range(2):
        procs.start(f"w{index}", "worker", "--run", "resume-me", "--id", f"w{index}",
                    "--batch", "4", "--record", str(records[index]))
    wait_for(lambda: (s := run_status(client, "resume-me")) and s.evaluations >= 120, 60,
             "120 evaluations")
    procs.kill(first, signal.SIGKILL)
    second = procs.start("coordinator2", "coordinator", "--resume", str(run_dir), "--json")
    summary = _finish(procs, second, timeout=180, name="coordinator2")
    assert summary["evaluations"] == 400
    _assert_ledger_matches_records(run_dir, records, summary)


def _assert_ledger_matches_records(run_dir: Path, records: list[Path],
                                   summary: dict[str, Any]) -> None:
    state = read_checkpoint(run_dir)
    completed = set(state["ledger"]["completed"])
    assert state["strategy"]["evaluations"] == len(completed) == summary["evaluations"]
    accepted = [r["job_id"] for r in read_records(records) if r["ack"] == "accepted"]
    assert len(accepted) == len(set(accepted)), "a job was inserted twice"
    assert set(accepted) <= completed, "an acknowledged evaluation was lost"
