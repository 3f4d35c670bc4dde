"""The coordinator process: breeds on demand, leases jobs over zenoh, inserts results.

Threads: one per queryable (jobs, results, status), one reading worker liveliness, and the
main loop that expires leases, requeues the jobs of vanished workers, checkpoints, publishes
progress and decides when the run is over. One lock guards the strategy and the ledger.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from robot_agents import find_world
from schemas import (
    Ack,
    ErrorReply,
    JobBatch,
    JobRequest,
    Keys,
    Program,
    ProtocolVersionError,
    ResultBatch,
    SchemaError,
    Status,
    unpack,
)

from ._checkpoint import ResultLog, read_checkpoint, write_checkpoint
from ._ledger import Ledger, Outcome
from ._runconfig import RunConfig
from ._strategy import SteadyState, Strategy

__all__ = ["CoordinatorService"]

log = logging.getLogger("evofleet.coordinator")
NO_FITNESS = -1e9
RESULT_THREADS = 4
"""Threads answering result hand-ins: the batches of workers that hand in together wait on
the disk together and share one fdatasync (the result log's group commit)."""
KNOWN_KEPT = 200_000
"""Outcomes kept for ``dispatch.reuse_outcomes`` (the oldest go first), programs."""
REUSED_PER_JOB = 4
"""Known outcomes told per job a request gets at most: bounds the time a request holds the
lock when the population is full of copies."""


class CoordinatorService:
    """One run's coordinator on an open zenoh session."""

    def __init__(self, session: zenoh.Session, config: RunConfig, run_dir: Path,
                 keys: Keys | None = None, resume: bool = False, curve: bool = True) -> None:
        self.session = session
        self.curve = curve
        """Draw fitness_curve.png with the other outputs (False: the caller draws it)."""
        self.config = config
        self.keys = keys or Keys()
        self.run_dir = run_dir
        self.world_text = find_world(config.env).read_text()
        self.world_name = Path(config.env).stem
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._wake = threading.Event()
        """Set when the main loop should look at once (the run decided, a worker told so,
        stop()) rather than at its next tick."""
        self._started = time.monotonic()
        self._wall_before = 0.0
        self.counters = {"duplicates": 0, "late": 0, "rejected": 0}
        self.reused = 0
        """Evaluations told a known outcome instead of being sent out (reuse_outcomes)."""
        self._known: dict[tuple[str, ...], tuple[float, int]] | None = (
            {} if config.dispatch.reuse_outcomes else None)
        """Program -> (fitness, moves) of the results accepted so far, with reuse_outcomes."""
        self._held_back: list[tuple[str, Program, float, int]] = []
        """Known outcomes of programs bred since the last hand-in: (job id, program, fitness,
        moves), told with the next results."""
        self.workers: dict[str, float | None] = {}  # worker -> time it vanished (None: alive)
        self.told_done: set[str] = set()  # workers whose job request was answered 'done'
        self.done_reason: str | None = None
        run_dir.mkdir(parents=True, exist_ok=True)
        if resume:
            self._restore()
        else:
            self.strategy: Strategy = SteadyState(config.gp, seed=config.seed)
            self.ledger = Ledger(config.run)
            (run_dir / "run.json").write_text(json.dumps(_describe(config), indent=2) + "\n")
        self.log = ResultLog(run_dir)

    # ----------------------------------------------------------------- lifecycle
    def run(self, on_progress: Callable[[Status], None] | None = None) -> dict[str, Any]:
        """Serve until the run ends; returns the summary (also written to summary.json)."""
        self._checkpoint()
        handlers = [
            (self.keys.jobs(self.config.run), self._on_jobs),
            (self.keys.results(self.config.run), self._on_results),
            (self.keys.status(self.config.run), self._on_status),
        ]
        queryables = [self.session.declare_queryable(key, complete=True) for key, _ in handlers]
        threads = [threading.Thread(target=self._serve, args=(q, key, fn), daemon=True,
                                    name=f"serve-{key}") for q, (key, fn) in
                   zip(queryables, handlers, strict=True)
                   for _ in range(RESULT_THREADS if fn == self._on_results else 1)]
        alive = self.session.liveliness().declare_subscriber(
            self.keys.workers(self.config.run), history=True)
        threads.append(threading.Thread(target=self._watch_workers, args=(alive,), daemon=True))
        publisher = self.session.declare_publisher(self.keys.progress(self.config.run))
        for thread in threads:
            thread.start()
        try:
            self._main_loop(publisher, on_progress)
        finally:
            self._stop.set()
            for q in queryables:
                q.undeclare()
            alive.undeclare()
            publisher.undeclare()
            # Threads still blocked in a zenoh receive when the interpreter exits abort the
            # process ("exception not rethrown"): their channels are closed now, so they end.
            for thread in threads:
                thread.join(timeout=5.0)
            self.log.close()
        return self.summary()

    def stop(self) -> None:
        """Ask the main loop to end (e.g. on SIGTERM); state is checkpointed first."""
        self._stop.set()
        self._wake.set()

    def _main_loop(self, publisher: zenoh.Publisher,
                   on_progress: Callable[[Status], None] | None) -> None:
        last_checkpoint = last_progress = time.monotonic()
        done_at: float | None = None
        while not self._stop.is_set():
            self._wake.wait(0.02)
            self._wake.clear()
            now = time.monotonic()
            with self._lock:
                self._expire(now)
                if self.done_reason is None:
                    self.done_reason = self.strategy.stop_reason()
                    if self.done_reason is not None:
                        done_at = now
            if now - last_checkpoint >= self.config.dispatch.checkpoint_s:
                self._checkpoint()
                last_checkpoint = now
            if now - last_progress >= 0.25 or done_at == now:
                status = self.status()
                publisher.put(status.encode())
                if on_progress:
                    on_progress(status)
                last_progress = now
            if done_at is not None and (now - done_at >= self.config.dispatch.linger_s
                                        or self._every_worker_told()):
                break
        self._checkpoint()
        self._write_outputs()

    # ----------------------------------------------------------------- serving
    def _serve(self, queryable: zenoh.Queryable, key: str,
               handler: Callable[[bytes], bytes]) -> None:
        """Answer on this run's own key, also to wildcard queries (so ACLs can be exact)."""
        for query in queryable:
            with query:
                if self._stop.is_set():
                    query.reply_err(ErrorReply("coordinator is shutting down; retry",
                                               code="unavailable").encode())
                    continue
                payload = query.payload.to_bytes() if query.payload is not None else b""
                try:
                    query.reply(key, handler(payload))
                except ProtocolVersionError as exc:
                    self._reject(query, exc.reason, "version")
                except SchemaError as exc:
                    self._reject(query, exc.reason, "bad_request")
                except Exception as exc:
                    log.exception("internal error answering %s", query.key_expr)
                    self._reject(query, f"internal error: {exc}", "internal")

    def _reject(self, query: zenoh.Query, reason: str, code: str) -> None:
        with self._lock:
            self.counters["rejected"] += 1
        query.reply_err(ErrorReply(reason, code=code).encode())

    def _on_jobs(self, payload: bytes) -> bytes:
        request = JobRequest.decode(payload)
        if request.task != self.config.task:
            raise SchemaError(f"this run evolves task {self.config.task!r}, the worker offers "
                              f"{request.task!r}; start the worker with the run's task")
        now = time.monotonic()
        deadline = now + self.config.dispatch.lease_s
        with self._lock:
            self.workers.setdefault(request.worker, None)
            self.ledger.renew(request.worker, request.renew, deadline)
            if self.ledger.release(request.worker, request.release):
                log.info("%s released %d job(s) it could not finish", request.worker,
                         len(request.release))
            over = self.done_reason is not None or self.strategy.stop_reason() is not None
            jobs = [] if over else self._lease(request, deadline)
            retry = 0.0 if jobs else self.config.dispatch.retry_s
            done = self.done_reason is not None
            if done and request.max_jobs > 0 and not request.renew:
                # it asked for work after handing in what it had: nothing of it is in flight
                # (a worker reading ahead renews the batch it still evaluates)
                self.told_done.add(request.worker)
                self._wake.set()
        return JobBatch(run=self.config.run, task=self.config.task, env=self.world_name,
                        world=self.world_text, budget=self._budget(),
                        lease_s=self.config.dispatch.lease_s, jobs=tuple(jobs), retry_s=retry,
                        done=done).encode()

    def _lease(self, request: JobRequest, deadline: float) -> list[Any]:
        from schemas import Job

        jobs: list[Job] = []
        wanted = min(request.max_jobs, self.config.dispatch.max_batch)
        reused = 0
        while len(jobs) < wanted:
            queued = self.ledger.take_queued(request.worker)
            if queued is None:
                program = self.strategy.ask()
                if program is None:
                    break
                if reused < REUSED_PER_JOB * wanted and self._hold_back(program):
                    reused += 1
                    continue
                queued = (self.ledger.new_id(), program.tokens)
            job_id, tokens = queued
            self.ledger.lease(job_id, tokens, request.worker, deadline)
            jobs.append(Job(job_id, tokens))
        if not jobs and self._held_back:
            # Nothing goes out with them, and there may be nothing out at all (the last of
            # the initial population a copy): no hand-in would come to tell them.
            records: list[dict[str, Any]] = []
            self._tell_held_back(records)
            self.log.write(records)
        return jobs

    def _hold_back(self, program: Program) -> bool:
        """Keep ``program``'s known outcome, if it has one, to be told with the next results.

        Told at once, copies would join the population ahead of the children still out for
        evaluation, and a few good programs would fill it; held back for a hand-in, a copy
        waits about as long as an evaluation would have.
        """
        known = self._known.get(program.tokens) if self._known is not None else None
        if known is None:
            return False
        self._held_back.append((self.ledger.new_id(), program, *known))
        return True

    def _tell_held_back(self, records: list[dict[str, Any]]) -> None:
        """Tell the known outcomes held back so far (logged like any result)."""
        for job_id, program, fitness, moves in self._held_back:
            if self.strategy.stop_reason() is not None:
                break  # the run is decided: like results that come in late
            self.ledger.settle(job_id, finished=False)
            self.strategy.tell(program, fitness)
            records.append(_record(job_id, program.tokens, fitness, "", moves))
            self.reused += 1
        self._held_back.clear()

    def _remember(self, program: tuple[str, ...], fitness: float, moves: int) -> None:
        known = self._known
        if known is not None and program not in known:
            known[program] = (fitness, moves)
            if len(known) > KNOWN_KEPT:
                del known[next(iter(known))]  # the oldest

    def _on_results(self, payload: bytes) -> bytes:
        batch = ResultBatch.decode(payload, issued=self._issued)
        lists: dict[str, list[str]] = {Outcome.ACCEPTED: [], Outcome.DUPLICATE: [],
                                       Outcome.LATE: []}
        records = []
        with self._lock:
            for result in batch.results:
                over = self.done_reason is not None or self.strategy.stop_reason() is not None
                outcome = self.ledger.settle(result.job_id, finished=over)
                lists[outcome].append(result.job_id)
                if outcome == Outcome.ACCEPTED:
                    # ResultBatch.decode has validated the tokens (or found them to be the ones
                    # this run issued for the job): no second pass over them
                    self.strategy.tell(Program(result.program), result.fitness)
                    self._remember(result.program, result.fitness, result.moves)
                    records.append(_record(result.job_id, result.program, result.fitness,
                                           batch.worker, result.moves))
            self._tell_held_back(records)
            ticket = self.log.write(records)
            self.counters["duplicates"] += len(lists[Outcome.DUPLICATE])
            self.counters["late"] += len(lists[Outcome.LATE])
            if self.done_reason is None and self.strategy.stop_reason() is not None:
                self._wake.set()  # decided: the workers are told as soon as it is published
        # Durable before it is acknowledged: the reply is sent only after this returns. Out of
        # the lock, so breeding goes on while the disk works, and batches arriving meanwhile
        # share the sync.
        self.log.sync(ticket)
        return Ack(accepted=tuple(lists[Outcome.ACCEPTED]),
                   duplicate=tuple(lists[Outcome.DUPLICATE]),
                   late=tuple(lists[Outcome.LATE])).encode()

    def _issued(self, job_id: str) -> tuple[str, ...] | None:
        """The program leased as ``job_id``: a result echoing it needs no second validation.
        Read without the lock (one dict look-up); a lease that ends meanwhile only means that
        the result's program is validated after all."""
        lease = self.ledger.leases.get(job_id)
        return lease.program if lease is not None else None

    def _on_status(self, payload: bytes) -> bytes:
        if payload:  # a status query needs no payload; one that is sent must be well formed
            unpack(payload, "status_request")
        return self.status().encode()

    def _every_worker_told(self) -> bool:
        """Every worker has been told the run is over, or has vanished and had its jobs
        requeued (so none is left waiting and the ledger holds no lease of a dead worker)."""
        with self._lock:
            return all(worker in self.told_done for worker in self.workers)

    # ----------------------------------------------------------------- failures
    def _watch_workers(self, subscriber: zenoh.Subscriber) -> None:
        for sample in subscriber:
            worker = str(sample.key_expr).rsplit("/", 1)[-1]
            with self._lock:
                if sample.kind == zenoh.SampleKind.PUT:
                    self.workers[worker] = None
                else:
                    self.workers[worker] = time.monotonic()

    def _expire(self, now: float) -> None:
        taken = self.ledger.requeue_where(expired=now)
        for worker, vanished in list(self.workers.items()):
            if vanished is not None and now - vanished > self.config.dispatch.grace_s:
                taken += self.ledger.requeue_where(worker=worker)
                del self.workers[worker]
        if taken:
            log.info("requeued %d job(s)", taken)

    # ----------------------------------------------------------------- state
    def _budget(self) -> int:
        from robot_agents import parse_world

        if not hasattr(self, "_steps"):
            self._steps = parse_world(self.world_text, self.world_name).steps
        return self._steps

    def status(self) -> Status:
        with self._lock:
            best = self.strategy.best
            return Status(
                run=self.config.run, task=self.config.task, env=self.world_name,
                state="done" if self.done_reason else "running", seed=self.config.seed,
                evaluations=self.strategy.evaluations,
                generations=self.strategy.generations,
                best_fitness=best[1] if best else NO_FITNESS,
                best_program=best[0].to_text() if best else "",
                solved=bool(best and best[1] >= self.config.gp.target_fitness),
                population=self.config.gp.population,
                workers=sum(1 for v in self.workers.values() if v is None),
                leased=len(self.ledger.leases), queued=len(self.ledger.queue),
                requeued=self.ledger.requeued, wall_s=self._wall(),
                stop_reason=self.done_reason or "", **self.counters)

    def _wall(self) -> float:
        return self._wall_before + time.monotonic() - self._started

    def _checkpoint(self) -> None:
        with self._lock:
            state = {"config": _describe(self.config), "strategy": self.strategy.state(),
                     "ledger": self.ledger.state(), "counters": dict(self.counters),
                     "reused": self.reused,
                     "wall_s": self._wall(), "done_reason": self.done_reason}
            write_checkpoint(self.run_dir, state)
            self.log.truncate()

    def _restore(self) -> None:
        state = read_checkpoint(self.run_dir)
        self.strategy = SteadyState.from_state(state["strategy"], self.config.gp)
        self.ledger = Ledger.from_state(state["ledger"])
        self.counters.update(state["counters"])
        self.reused = int(state.get("reused", 0))
        self._wall_before = float(state["wall_s"])
        replayed = 0
        for record in ResultLog.read(self.run_dir):
            if self.ledger.settle(record["job_id"], finished=False) == Outcome.ACCEPTED:
                program = Program.from_tokens(record["program"])
                self.strategy.tell(program, record["fitness"])
                self._remember(program.tokens, record["fitness"], int(record.get("moves", 0)))
                replayed += 1
        log.info("resumed %s at %d evaluations (%d replayed from the result log)",
                 self.config.run, self.strategy.evaluations, replayed)

    def summary(self) -> dict[str, Any]:
        status = self.status()
        return {"run": status.run, "task": status.task, "env": status.env, "seed": status.seed,
                "solved": status.solved, "best_fitness": status.best_fitness,
                "best_program": status.best_program, "evaluations": status.evaluations,
                "generations": round(status.generations, 3), "wall_s": round(status.wall_s, 3),
                "stop_reason": status.stop_reason, "population": status.population,
                "requeued": status.requeued, "duplicates": status.duplicates,
                "late": status.late, "rejected": status.rejected, "reused": self.reused,
                "run_dir": str(self.run_dir)}

    def _write_outputs(self) -> None:
        from ._report import write_run_outputs

        with self._lock:
            history = list(self.strategy.best_history)
        write_run_outputs(self.run_dir, self.summary(), history,
                          self.config.gp.population, curve=self.curve)


def _record(job_id: str, program: tuple[str, ...], fitness: float, worker: str,
            moves: int) -> dict[str, Any]:
    """A result log record of an accepted result (``worker`` "" for a known outcome told)."""
    return {"job_id": job_id, "program": list(program), "fitness": fitness, "worker": worker,
            "moves": moves}


def _describe(config: RunConfig) -> dict[str, Any]:
    from dataclasses import asdict

    return {"run": config.run, "task": config.task, "env": config.env, "seed": config.seed,
            "gp": asdict(config.gp), "dispatch": asdict(config.dispatch)}
