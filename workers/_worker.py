"""The worker loop: ask for jobs, evaluate them, hand the results in until acknowledged.

Everything that must not be lost goes through queries: a job request is answered with a batch
(possibly empty), a result batch with an acknowledgement. While a batch is being evaluated the
next one is asked for (one batch of read-ahead), so the coordinator breeds while the worker
evaluates and hands in; a heartbeat renews the leases of both, a worker that stops gives the
read-ahead batch back, and the worker's liveliness token lets the coordinator requeue its jobs
quickly should it die.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import zenoh

from schemas import (
    Ack,
    ErrorReply,
    JobBatch,
    JobRequest,
    Keys,
    Result,
    ResultBatch,
    SchemaError,
    Status,
)

from ._backends import Backend
from ._errors import EvaluationFailed

__all__ = ["Worker", "WorkerConfig", "default_worker_id"]

log = logging.getLogger("evofleet.worker")


def default_worker_id() -> str:
    host = "".join(c if c.isalnum() or c in "-_" else "-" for c in socket.gethostname())
    return f"{host[:40]}-{os.getpid()}"


@dataclass(frozen=True)
class WorkerConfig:
    """How a worker asks for and hands in work."""

    worker_id: str
    """This worker's id (letters, digits, '-', '_', '.')."""
    run: str | None = None
    """Run to work for; None serves whichever run answers."""
    batch: int = 8
    """Jobs asked for per request."""
    timeout_s: float = 5.0
    """Timeout of one query, s."""
    idle_s: float = 0.2
    """Longest pause when no coordinator answers, s (the pauses start at ``first_idle_s`` and
    double up to this)."""
    first_idle_s: float = 0.01
    """First pause when no coordinator answers, s: a worker started with its coordinator asks
    again soon after that coordinator begins to serve."""
    exit_when_done: bool = True
    """Leave once the run reports it is over."""
    give_up_s: float = 2.0
    """After the run is over, stop retrying unacknowledged results after this long, s (a
    decided run counts them only as late, and its coordinator may be gone)."""
    record: str | None = None
    """File to append one JSON line per acknowledged result to (job id and verdict)."""
    read_ahead: bool = True
    """Ask for the next batch while this one is evaluated (one batch ahead); False: take turns
    with the coordinator (e.g. a slow physical robot that should not hold a second batch)."""


class Worker:
    """One worker process's loop on an open session."""

    def __init__(self, session: zenoh.Session, backend: Backend, config: WorkerConfig,
                 keys: Keys | None = None,
                 on_run_over: Callable[[str], None] | None = None) -> None:
        self.session = session
        self.backend = backend
        self.config = config
        self.keys = keys or Keys()
        self.stop_event = threading.Event()
        self.tokens: dict[str, zenoh.LivelinessToken] = {}
        self._progress: dict[str, zenoh.Subscriber[None]] = {}
        self.done_runs: set[str] = set()
        """Runs known to be over, told in a job batch or heard in the coordinator's status: a
        batch of theirs is not evaluated further (its results would only be late)."""
        self.evaluated = 0
        self.acknowledged = 0
        self.failed: str | None = None
        """Why the worker stopped on a fatal evaluation failure (None otherwise)."""
        self._ahead: _ReadAhead | None = None
        self._on_run_over = on_run_over
        """Called (on zenoh's thread) when a run this worker evaluates for is heard to be over,
        so that a long evaluation can end between two moves."""

    def run(self) -> int:
        """Serve until stopped or the run is over; returns the number of evaluations."""
        idle = self.config.first_idle_s
        try:
            while not self.stop_event.is_set():
                batches = self._next_batches()
                if batches is None:
                    if self._over():
                        break  # told it is over, and its coordinator has gone
                    self.stop_event.wait(idle)
                    idle = min(2 * idle, self.config.idle_s)
                    continue
                idle = self.config.first_idle_s
                if self.config.read_ahead and any(b.jobs for b in batches):
                    self._ahead = _ReadAhead(self, batches)
                if not self._work(batches):
                    break
        finally:
            self._give_back_read_ahead()
            for token in self.tokens.values():
                token.undeclare()
            for subscriber in self._progress.values():
                subscriber.undeclare()
        return self.evaluated

    def _over(self) -> bool:
        """The run this worker serves (or every run it has worked for) is known to be over,
        and the worker is to leave then."""
        if not self.config.exit_when_done:
            return False
        if self.config.run is not None:
            return self.config.run in self.done_runs
        return bool(self.tokens) and set(self.tokens) <= self.done_runs

    def _next_batches(self) -> list[JobBatch] | None:
        """The read-ahead reply if there is one, else a fresh request's."""
        ahead, self._ahead = self._ahead, None
        batches = ahead.result() if ahead is not None else None
        if batches is None or all(b.done and not b.jobs for b in batches):
            # Asked while results were in flight: ask again, now that they are handed in,
            # so that the coordinator knows this worker has nothing left when it says done.
            batches = self._ask()
        return batches

    def _give_back_read_ahead(self) -> None:
        """Release the jobs of a read-ahead batch that will not be evaluated now."""
        ahead, self._ahead = self._ahead, None
        for batch in (ahead.result() or []) if ahead is not None else []:
            if batch.jobs:
                self._release(batch.run, tuple(job.job_id for job in batch.jobs))
                log.info("gave back %d read-ahead job(s) of %s", len(batch.jobs), batch.run)

    def held_ahead(self, run: str) -> tuple[str, ...]:
        """Job ids of ``run`` leased by the read-ahead request (once its reply is in)."""
        ahead = self._ahead
        return ahead.job_ids(run) if ahead is not None else ()

    def _work(self, batches: list[JobBatch]) -> bool:
        """Evaluate what came; False when it is time to leave."""
        pause = min((b.retry_s for b in batches if not b.jobs and not b.done), default=0.0)
        for batch in batches:
            if batch.done:
                self.done_runs.add(batch.run)
            if batch.jobs:
                self._evaluate_batch(batch)
        if all(b.done and not b.jobs for b in batches) and self.config.exit_when_done:
            return False
        if pause and not any(b.jobs for b in batches):
            self.stop_event.wait(pause)
        return True

    def _ask(self, renew: tuple[str, ...] = ()) -> list[JobBatch] | None:
        request = JobRequest(worker=self.config.worker_id, task=self.backend.task,
                             space=self.backend.space, physical=self.backend.physical,
                             max_jobs=self.config.batch, renew=renew)
        key = self.keys.jobs(self.config.run or "*")
        batches = []
        for reply in self._get(key, request.encode()):
            if reply.ok is None:
                _log_error(key, reply)
                continue
            try:
                batches.append(JobBatch.decode(reply.ok.payload.to_bytes()))
            except SchemaError as exc:
                log.error("ignoring a job batch from %s: %s", key, exc.reason)
        return batches or None

    def _get(self, key: str, payload: bytes) -> list[zenoh.Reply]:
        try:
            return list(self.session.get(key, payload=payload, timeout=self.config.timeout_s))
        except zenoh.ZError as exc:
            log.warning("query %s failed: %s", key, exc)
            return []

    def _evaluate_batch(self, batch: JobBatch) -> None:
        if batch.run not in self.tokens:
            self.tokens[batch.run] = self.session.liveliness().declare_token(
                self.keys.worker(batch.run, self.config.worker_id))
            self._progress[batch.run] = self.session.declare_subscriber(
                self.keys.progress(batch.run), partial(self._on_progress, batch.run))
        received = time.monotonic()
        pending = {job.job_id for job in batch.jobs}
        results: list[Result] = []
        failure: EvaluationFailed | None = None
        # an evaluated job stays leased to this worker until its result is handed in
        with _Heartbeat(self, batch) as heartbeat:
            for job in batch.jobs:
                if self.stop_event.is_set() or batch.run in self.done_runs:
                    break
                try:
                    results.append(self.backend.evaluate(batch, job))
                except EvaluationFailed as exc:
                    failure = exc
                    break
                pending.discard(job.job_id)
                self.evaluated += 1
            heartbeat.hold(tuple(r.job_id for r in results))
            if results:
                self._hand_in(batch.run, results, received)
        if pending:
            self._release(batch.run, tuple(sorted(pending)))
        if failure is not None:
            report = (log.info if failure.halted else log.error if failure.fatal
                      else log.warning)
            report("job failed, %d job(s) given back: %s", len(pending), failure)
            if failure.fatal:
                self.failed = str(failure)
                self.stop_event.set()

    def _on_progress(self, run: str, sample: zenoh.Sample) -> None:
        """A status publication of ``run``'s coordinator (zenoh's thread): note that it is
        over."""
        try:
            status = Status.decode(sample.payload.to_bytes())
        except SchemaError as exc:
            log.warning("ignoring a status on %s: %s", sample.key_expr, exc.reason)
            return
        if status.state == "done" and status.run == run and run not in self.done_runs:
            self.done_runs.add(run)
            if self._on_run_over is not None and self.config.exit_when_done:
                self._on_run_over(run)

    def _release(self, run: str, job_ids: tuple[str, ...]) -> None:
        """Give unfinished jobs back so the coordinator redoes them elsewhere at once."""
        request = JobRequest(worker=self.config.worker_id, task=self.backend.task, max_jobs=0,
                             release=job_ids)
        self._get(self.keys.jobs(run), request.encode())

    def _hand_in(self, run: str, results: list[Result], received: float) -> None:
        """Retry until the coordinator acknowledges (or refuses) the results; a stopping
        worker still hands in once what it has evaluated."""
        payload = ResultBatch(worker=self.config.worker_id, results=tuple(results)).encode()
        key = self.keys.results(run)
        delay, started = 0.05, time.monotonic()
        while True:
            for reply in self._get(key, payload):
                if reply.ok is not None:
                    self._acknowledged(run, Ack.decode(reply.ok.payload.to_bytes()),
                                       time.monotonic() - received)
                    return
                if _log_error(key, reply) == "bad_request":
                    return  # retrying a refused batch cannot succeed
            if self.stop_event.is_set():
                log.warning("stopping with %d result(s) of %s not acknowledged; their leases "
                            "run out and the jobs are redone", len(results), run)
                return
            if run in self.done_runs and time.monotonic() - started > self.config.give_up_s:
                log.warning("run %s is over and %d result(s) were never acknowledged", run,
                            len(results))
                return
            self.stop_event.wait(delay)
            delay = min(delay * 2, 1.0)


    def _acknowledged(self, run: str, ack: Ack, latency_s: float) -> None:
        """Count an acknowledgement; ``latency_s`` runs from the batch's arrival to its ack."""
        self.acknowledged += len(ack.accepted) + len(ack.duplicate) + len(ack.late)
        if self.config.record is None:
            return
        lines = [json.dumps({"run": run, "job_id": job_id, "ack": verdict,
                             "batch_latency_s": round(latency_s, 6)})
                 for verdict, ids in (("accepted", ack.accepted), ("duplicate", ack.duplicate),
                                      ("late", ack.late)) for job_id in ids]
        with open(self.config.record, "a") as handle:
            handle.write("".join(line + "\n" for line in lines))


class _Heartbeat:
    """Renews the leases of a batch every third of its lease while it is evaluated and handed
    in, and those of the read-ahead batch."""

    def __init__(self, worker: Worker, batch: JobBatch) -> None:
        self.worker, self.batch = worker, batch
        self.held: tuple[str, ...] = tuple(job.job_id for job in batch.jobs)
        """Job ids still leased to this worker (replaced whole: the beat thread reads it)."""
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._beat, daemon=True)

    def hold(self, job_ids: tuple[str, ...]) -> None:
        """From now on renew only ``job_ids`` (the rest were given up)."""
        self.held = job_ids

    def __enter__(self) -> _Heartbeat:
        if self.batch.lease_s > 0:
            self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.done.set()

    def _beat(self) -> None:
        worker = self.worker
        while not self.done.wait(self.batch.lease_s / 3):
            renew = (*self.held, *worker.held_ahead(self.batch.run))
            request = JobRequest(worker=worker.config.worker_id, task=worker.backend.task,
                                 max_jobs=0, renew=renew)
            worker._get(worker.keys.jobs(self.batch.run), request.encode())


class _ReadAhead:
    """The next job request, sent in the background while ``current`` is evaluated. It also
    renews the leases of ``current``: the coordinator sees that work is still in flight."""

    def __init__(self, worker: Worker, current: list[JobBatch]) -> None:
        renew = tuple(job.job_id for batch in current for job in batch.jobs)
        self._batches: list[JobBatch] | None = None
        self._arrived = threading.Event()
        self._thread = threading.Thread(target=self._ask, args=(worker, renew), daemon=True,
                                        name="read-ahead")
        self._thread.start()

    def _ask(self, worker: Worker, renew: tuple[str, ...]) -> None:
        try:
            self._batches = worker._ask(renew)
        finally:
            self._arrived.set()

    def result(self) -> list[JobBatch] | None:
        """The reply (waits for it: a query always ends, at the latest at its timeout)."""
        self._thread.join()
        return self._batches

    def job_ids(self, run: str) -> tuple[str, ...]:
        if not self._arrived.is_set():
            return ()
        return tuple(job.job_id for batch in self._batches or [] if batch.run == run
                     for job in batch.jobs)


def _log_error(key: str, reply: zenoh.Reply) -> str:
    """Log an error reply; returns its code ('timeout' for zenoh's own errors)."""
    raw = reply.err.payload.to_bytes() if reply.err is not None else b""
    try:
        error = ErrorReply.decode(raw)
    except SchemaError:
        log.debug("no answer from %s (%s)", key, raw[:80])
        return "timeout"
    log.error("%s refused: %s", key, error.reason)
    return error.code
