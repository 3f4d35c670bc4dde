"""The worker's read-ahead on a real router and coordinator: the next batch is leased while one
is evaluated, its leases are renewed while it waits, and a stopping worker gives it back."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from coordinator import CoordinatorService, load_run_config
from schemas import Job, JobBatch, Result, free_endpoint, open_session
from workers import Backend, Worker, WorkerConfig

pytestmark = pytest.mark.integration


class SlowBackend(Backend):
    """Takes ``seconds`` per job; records how many jobs the coordinator had leased meanwhile."""

    def __init__(self, seconds: float, service: CoordinatorService) -> None:
        self.seconds = seconds
        self.service = service
        self.leased_while_evaluating: list[int] = []
        self.started = threading.Event()

    def evaluate(self, batch: JobBatch, job: Job) -> Result:
        self.started.set()
        time.sleep(self.seconds)
        with self.service._lock:
            self.leased_while_evaluating.append(len(self.service.ledger.leases))
        return Result(job_id=job.job_id, program=job.program, fitness=-float(len(job.program)))


class Fleet:
    """A router, an in-process coordinator serving one run, and sessions for workers."""

    def __init__(self, tmp: Path, lease_s: float, budget: int) -> None:
        self.endpoint = free_endpoint()
        run_file = tmp / "run.toml"
        run_file.write_text(f'task = "reaching"\nenv = "A"\nseed = 3\n[gp]\npopulation = 20\n'
                            f"max_evaluations = {budget}\nstagnation_generations = 1000.0\n"
                            f"[dispatch]\nlease_s = {lease_s}\ngrace_s = 5.0\n"
                            "checkpoint_s = 0.5\nlinger_s = 0.5\n")
        self.config = load_run_config(run_file, run="ahead")
        self.tmp = tmp
        self.summary: dict[str, Any] | None = None

    def serve(self, session: Any) -> CoordinatorService:
        service = CoordinatorService(session, self.config, self.tmp / "run")
        self.thread = threading.Thread(target=self._run, args=(service,), daemon=True)
        self.thread.start()
        return service

    def _run(self, service: CoordinatorService) -> None:
        self.summary = service.run()


@pytest.fixture
def sessions(tmp_path: Path) -> Iterator[tuple[Fleet, Any, Any]]:
    fleet = Fleet(tmp_path, lease_s=1.5, budget=10_000)
    with open_session("router", listen=[fleet.endpoint]), \
            open_session("client", connect=[fleet.endpoint]) as coordinator_session, \
            open_session("client", connect=[fleet.endpoint]) as worker_session:
        yield fleet, coordinator_session, worker_session


def _start_worker(session: Any, backend: Backend, batch: int) -> tuple[Worker, threading.Thread]:
    worker = Worker(session, backend, WorkerConfig(worker_id="w0", run="ahead", batch=batch,
                                                   timeout_s=2.0))
    thread = threading.Thread(target=worker.run, daemon=True)
    thread.start()
    return worker, thread


def wait_until(predicate: Callable[[], bool], what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def test_next_batch_is_leased_and_renewed_while_one_is_evaluated(
        sessions: tuple[Fleet, Any, Any]) -> None:
    fleet, coordinator_session, worker_session = sessions
    service = fleet.serve(coordinator_session)
    # 4 jobs of 0.5 s: a batch takes 2 s, longer than the 1.5 s lease, and the read-ahead
    # batch waits as long again; only the heartbeat keeps both leased.
    backend = SlowBackend(0.5, service)
    worker, thread = _start_worker(worker_session, backend, batch=4)
    assert backend.started.wait(20)
    # Eight acknowledged: the read-ahead batch is handed in too, having waited 2 s for its
    # turn and been evaluated for 2 s more, each longer than its 1.5 s lease.
    wait_until(lambda: worker.acknowledged >= 8, "two batches handed in")
    with service._lock:
        expired = service.ledger.requeued
    worker.stop_event.set()
    thread.join(20)
    service.stop()
    fleet.thread.join(20)
    assert max(backend.leased_while_evaluating) == 8  # the batch in hand and the next one
    assert expired == 0  # no lease ran out, though each waited longer than its term
    assert worker.acknowledged == worker.evaluated > 4


def test_a_stopping_worker_gives_back_the_batch_it_read_ahead(
        sessions: tuple[Fleet, Any, Any]) -> None:
    fleet, coordinator_session, worker_session = sessions
    service = fleet.serve(coordinator_session)
    backend = SlowBackend(0.2, service)
    worker, thread = _start_worker(worker_session, backend, batch=4)
    assert backend.started.wait(20)
    wait_until(lambda: len(worker.held_ahead("ahead")) == 4, "the read-ahead batch")
    worker.stop_event.set()
    thread.join(20)
    assert not thread.is_alive()
    with service._lock:
        held = [lease for lease in service.ledger.leases.values() if lease.worker == "w0"]
        queued = len(service.ledger.queue)
    service.stop()
    fleet.thread.join(20)
    assert held == []  # nothing left leased to a worker that is gone
    assert queued >= 4  # the read-ahead batch at least, back in the queue at once
    assert worker.acknowledged == worker.evaluated


def test_a_batch_of_a_run_decided_meanwhile_is_left_unevaluated(tmp_path: Path) -> None:
    # Batches of 16 on a budget of 24: the second hand-in decides the run while the third
    # batch, read ahead before that, is in hand. The coordinator publishes that the run is
    # over, and the worker evaluates no more of it (its results would only be late).
    fleet = Fleet(tmp_path, lease_s=30.0, budget=24)
    with open_session("router", listen=[fleet.endpoint]), \
            open_session("client", connect=[fleet.endpoint]) as coordinator_session, \
            open_session("client", connect=[fleet.endpoint]) as worker_session:
        service = fleet.serve(coordinator_session)
        backend = SlowBackend(0.02, service)
        worker, thread = _start_worker(worker_session, backend, batch=16)
        thread.join(30)
        fleet.thread.join(30)
    assert not thread.is_alive() and fleet.summary is not None
    assert fleet.summary["stop_reason"] == "budget"
    assert "ahead" in worker.done_runs
    assert 32 <= len(backend.leased_while_evaluating) < 40  # 52 when it finishes every batch
