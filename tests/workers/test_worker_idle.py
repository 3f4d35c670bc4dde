"""A worker that finds no coordinator asks again soon, then less and less often; one that hears
its run is over stops evaluating it."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from schemas import JobBatch, Status
from workers import SimBackend, Worker, WorkerConfig


class _Pauses:
    """Stands in for the worker's stop event: records each pause and stops after ``count``."""

    def __init__(self, count: int) -> None:
        self.count = count
        self.pauses: list[float] = []

    def is_set(self) -> bool:
        return len(self.pauses) >= self.count

    def wait(self, timeout: float) -> bool:
        self.pauses.append(timeout)
        return self.is_set()


def test_pauses_without_a_coordinator_start_short_and_double_up_to_idle_s() -> None:
    worker = Worker(session=Any, backend=SimBackend(),
                    config=WorkerConfig(worker_id="w", first_idle_s=0.01, idle_s=0.2))
    pauses = _Pauses(count=8)
    worker.stop_event = pauses  # type: ignore[assignment]
    worker._next_batches = lambda: None  # type: ignore[method-assign]
    worker.run()
    assert pauses.pauses == [0.01, 0.02, 0.04, 0.08, 0.16, 0.2, 0.2, 0.2]


def test_an_answer_starts_the_pauses_again_from_the_first() -> None:
    worker = Worker(session=Any, backend=SimBackend(),
                    config=WorkerConfig(worker_id="w", first_idle_s=0.01, idle_s=0.2))
    pauses = _Pauses(count=5)
    worker.stop_event = pauses  # type: ignore[assignment]
    replies: list[list[JobBatch] | None] = [None, None, None, [], None, None]
    worker._next_batches = lambda: replies.pop(0)  # type: ignore[method-assign]
    worker._work = lambda batches: True  # type: ignore[method-assign]
    worker.run()
    assert pauses.pauses == [0.01, 0.02, 0.04, 0.01, 0.02]


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class _Sample:
    payload: _Payload
    key_expr: str = "evofleet/r1/progress"


_RUNNING = Status(run="r1", task="reaching", env="A", state="running", seed=1, evaluations=5,
                  generations=0.1, best_fitness=1.0, best_program="Sp", solved=False,
                  population=50, workers=1, leased=3, queued=0, requeued=0, duplicates=0,
                  late=0, rejected=0, wall_s=0.5)


def test_only_a_done_status_of_its_own_run_marks_a_run_decided() -> None:
    worker = Worker(session=Any, backend=SimBackend(), config=WorkerConfig(worker_id="w"))
    hear = worker._on_progress
    hear("r1", _Sample(_Payload(_RUNNING.encode())))  # type: ignore[arg-type]
    hear("r1", _Sample(_Payload(b"\x93not a status")))  # type: ignore[arg-type]
    hear("r1", _Sample(_Payload(replace(_RUNNING, run="r2", state="done").encode())))  # type: ignore[arg-type]
    assert worker.done_runs == set()
    hear("r1", _Sample(_Payload(replace(_RUNNING, state="done").encode())))  # type: ignore[arg-type]
    assert worker.done_runs == {"r1"}


def test_a_worker_told_its_run_is_over_leaves_when_no_coordinator_answers() -> None:
    """Its coordinator has gone with the run: asking again would go on for ever."""
    told: list[str] = []
    worker = Worker(session=Any, backend=SimBackend(), config=WorkerConfig(worker_id="w"),
                    on_run_over=told.append)
    pauses = _Pauses(count=1000)
    worker.stop_event = pauses  # type: ignore[assignment]
    worker._next_batches = lambda: None  # type: ignore[method-assign]
    worker.tokens["r1"] = _Token()  # type: ignore[assignment]  # it has worked for r1
    worker._on_progress("r1", _Sample(_Payload(replace(_RUNNING, state="done").encode())))  # type: ignore[arg-type]
    worker._on_progress("r1", _Sample(_Payload(replace(_RUNNING, state="done").encode())))  # type: ignore[arg-type]
    assert told == ["r1"]  # once: a long evaluation may end between two moves
    worker.run()
    assert pauses.pauses == []  # left at once, no pause to ask again


def test_a_worker_that_stays_keeps_asking_after_its_run() -> None:
    worker = Worker(session=Any, backend=SimBackend(),
                    config=WorkerConfig(worker_id="w", run="r1", exit_when_done=False))
    pauses = _Pauses(count=3)
    worker.stop_event = pauses  # type: ignore[assignment]
    worker._next_batches = lambda: None  # type: ignore[method-assign]
    worker.done_runs.add("r1")
    worker.run()
    assert len(pauses.pauses) == 3


class _Token:
    def undeclare(self) -> None:
        pass
