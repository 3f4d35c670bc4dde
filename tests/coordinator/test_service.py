"""The coordinator service with its handlers driven directly: how long a lease lasts, when the
jobs of a late or vanished worker come back, and a resume from a result log torn by a crash.

The service stamps its leases with the monotonic clock; the tests bracket each request between
two readings of that clock and then hand ``_expire`` explicit instants, so that nothing waits.
"""

from __future__ import annotations

import shutil
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from coordinator import (
    CoordinatorService,
    DispatchConfig,
    GPConfig,
    ResultLog,
    RunConfig,
    config_of_run_dir,
    read_checkpoint,
)
from schemas import (
    Ack,
    JobBatch,
    JobRequest,
    Keys,
    Result,
    ResultBatch,
)

RUN = "service"
LEASE_S, GRACE_S = 30.0, 3.0
MARGIN_S = 0.01
"""How far past (or short of) an instant the expiry is looked at, s: far above the clock's
resolution, far below a lease or the grace."""
GP = GPConfig(population=20, max_evaluations=200, stagnation_generations=1000.0,
              target_fitness=1001.0)


def _service(session: Any, run_dir: Path, resume: bool = False) -> CoordinatorService:
    config = (config_of_run_dir(run_dir) if resume else
              RunConfig(run=RUN, env="A", seed=6, gp=GP,
                        dispatch=DispatchConfig(lease_s=LEASE_S, grace_s=GRACE_S)))
    return CoordinatorService(session, config, run_dir, resume=resume)


def _ask(service: CoordinatorService, worker: str, count: int = 4,
         renew: tuple[str, ...] = ()) -> tuple[list[str], float, float]:
    """A job request; the ids leased and the clock just before and just after it."""
    before = time.monotonic()
    reply = service._on_jobs(JobRequest(worker=worker, max_jobs=count, renew=renew).encode())
    after = time.monotonic()
    return [job.job_id for job in JobBatch.decode(reply).jobs], before, after


def _deadline(service: CoordinatorService, job_ids: list[str]) -> float:
    deadlines = {service.ledger.leases[job_id].deadline for job_id in job_ids}
    assert len(deadlines) == 1, deadlines  # one request, one term
    return deadlines.pop()


def _expire(service: CoordinatorService, now: float) -> int:
    """The main loop's look at ``now``; returns the requeued count after it."""
    with service._lock:
        service._expire(now)
    return service.status().requeued


# ------------------------------------------------------------------ lease expiry
def test_a_lease_runs_lease_s_from_its_grant_and_then_its_jobs_return(session: Any,
                                                                      tmp_path: Path) -> None:
    service = _service(session, tmp_path / "run")
    job_ids, before, after = _ask(service, "w1")
    deadline = _deadline(service, job_ids)
    assert before + LEASE_S <= deadline <= after + LEASE_S
    assert _expire(service, deadline - MARGIN_S) == 0
    assert _expire(service, deadline) == 0
    assert _expire(service, deadline + MARGIN_S) == len(job_ids) == 4
    status = service.status()
    assert (status.leased, status.queued) == (0, 4)
    again, _, _ = _ask(service, "w2")
    assert again == job_ids  # the requeued jobs go out first, to whoever asks
    service.log.close()


def _age(service: CoordinatorService, seconds: float) -> None:
    """As if every lease had been granted ``seconds`` earlier."""
    for lease in service.ledger.leases.values():
        lease.deadline -= seconds


def test_a_heartbeat_restarts_the_term_of_its_own_leases_only(session: Any,
                                                              tmp_path: Path) -> None:
    service = _service(session, tmp_path / "run")
    mine, _, _ = _ask(service, "w1")
    theirs, _, _ = _ask(service, "w2")
    _age(service, LEASE_S / 2)
    their_term = _deadline(service, theirs)
    # w1's heartbeat (a request for no new jobs) names its own jobs and w2's
    _, before, after = _ask(service, "w1", count=0, renew=(*mine, *theirs))
    renewed = _deadline(service, mine)
    assert before + LEASE_S <= renewed <= after + LEASE_S
    assert _deadline(service, theirs) == their_term
    assert _expire(service, their_term + MARGIN_S) == len(theirs)
    assert sorted(service.ledger.leases) == sorted(mine)
    assert _expire(service, renewed - MARGIN_S) == len(theirs)
    assert _expire(service, renewed + MARGIN_S) == len(theirs) + len(mine)
    service.log.close()


@dataclass(frozen=True)
class TokenSample:
    """What the liveliness subscriber hands the service: a worker's token appearing or gone."""

    key_expr: str
    kind: zenoh.SampleKind


def _tokens(service: CoordinatorService, worker: str, *kinds: zenoh.SampleKind) -> None:
    key = Keys().worker(RUN, worker)
    service._watch_workers([TokenSample(key, kind) for kind in kinds])  # type: ignore[arg-type]


def test_the_jobs_of_a_vanished_worker_return_after_the_grace(session: Any,
                                                              tmp_path: Path) -> None:
    service = _service(session, tmp_path / "run")
    gone, _, _ = _ask(service, "w1")
    kept, _, _ = _ask(service, "w2")
    _tokens(service, "w1", zenoh.SampleKind.PUT, zenoh.SampleKind.DELETE)
    vanished = service.workers["w1"]
    assert vanished is not None
    assert _expire(service, vanished + GRACE_S / 2) == 0
    assert _expire(service, vanished + GRACE_S + MARGIN_S) == len(gone)
    assert sorted(service.ledger.leases) == sorted(kept)  # well before any lease ends
    assert "w1" not in service.workers
    service.log.close()


def test_a_worker_back_within_the_grace_keeps_its_leases(session: Any, tmp_path: Path) -> None:
    service = _service(session, tmp_path / "run")
    held, _, _ = _ask(service, "w1")
    _tokens(service, "w1", zenoh.SampleKind.PUT, zenoh.SampleKind.DELETE)
    vanished = service.workers["w1"]
    assert vanished is not None
    _tokens(service, "w1", zenoh.SampleKind.PUT)  # its session came back (a router restart)
    assert _expire(service, vanished + GRACE_S + MARGIN_S) == 0
    assert sorted(service.ledger.leases) == sorted(held)
    service.log.close()


# ------------------------------------------------------------------ a torn result log
def _hand_in(service: CoordinatorService, worker: str = "w1") -> int:
    """One batch leased and its results handed in (a stand-in fitness per program); returns
    how many were accepted (the rest came in after the run was decided)."""
    reply = service._on_jobs(JobRequest(worker=worker, max_jobs=4).encode())
    results = tuple(Result(job.job_id, job.program, float(len(job.program) % 5), moves=2)
                    for job in JobBatch.decode(reply).jobs)
    ack = Ack.decode(service._on_results(ResultBatch(worker, results).encode()))
    assert len(ack.accepted) + len(ack.late) == len(results) and not ack.duplicate
    return len(ack.accepted)


def _record_starts(data: bytes) -> list[int]:
    """The offset of every record in a result log (length-prefixed msgpack)."""
    starts, offset = [], 0
    while offset < len(data):
        starts.append(offset)
        offset += 4 + struct.unpack_from("<I", data, offset)[0]
    assert offset == len(data)
    return starts


def test_a_log_torn_anywhere_in_its_last_record_resumes_from_the_complete_ones(
        session: Any, tmp_path: Path) -> None:
    """A crash mid-append leaves part of a record no worker was told was taken: ``--resume``
    replays the records before it, drops the torn one, and the run goes on to its end."""
    run_dir = tmp_path / "run"
    service = _service(session, run_dir)
    assert sum(_hand_in(service) for _ in range(5)) == 20
    service._checkpoint()
    assert sum(_hand_in(service) for _ in range(3)) == 12
    service.log.close()
    checkpoint = read_checkpoint(run_dir)
    records = ResultLog.read(run_dir)
    log_bytes = (run_dir / "results.wal").read_bytes()
    last = _record_starts(log_bytes)[-1]
    assert len(records) == 12 and len(log_bytes) - last > 20
    kept = set(checkpoint["ledger"]["completed"]) | {r["job_id"] for r in records[:-1]}

    resumed_dir = tmp_path / "resumed"
    shutil.copytree(run_dir, resumed_dir)
    for cut in range(last, len(log_bytes) + 1):  # no byte of it, each byte, all of it
        (resumed_dir / "results.wal").write_bytes(log_bytes[:cut])
        resumed = _service(session, resumed_dir, resume=True)
        whole = cut == len(log_bytes)
        assert resumed.strategy.evaluations == \
            checkpoint["strategy"]["evaluations"] + len(records) - (0 if whole else 1), cut
        assert resumed.ledger.completed == \
            (kept | {records[-1]["job_id"]} if whole else kept), cut
        resumed.log.close()

    # Resumed from a log torn in the middle of its last record, the run goes on to its end.
    (resumed_dir / "results.wal").write_bytes(log_bytes[:(last + len(log_bytes)) // 2])
    resumed = _service(session, resumed_dir, resume=True)
    resumed._checkpoint()  # as run() does before it serves
    while resumed.strategy.stop_reason() is None:
        _hand_in(resumed, worker="w2")
    resumed.log.close()
    assert resumed.strategy.stop_reason() == "budget"
    assert resumed.strategy.evaluations == GP.max_evaluations
    assert len(resumed.ledger.completed) == GP.max_evaluations
    assert all(r["worker"] == "w2" for r in ResultLog.read(resumed_dir))
