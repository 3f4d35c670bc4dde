"""``dispatch.reuse_outcomes``: a program evaluated before is told its known outcome again
instead of being sent out, and the run goes on as if it had been evaluated."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from coordinator import (
    ConfigError,
    CoordinatorService,
    DispatchConfig,
    GPConfig,
    ResultLog,
    RunConfig,
)
from schemas import (
    Ack,
    JobBatch,
    JobRequest,
    Program,
    Result,
    ResultBatch,
)

GP = GPConfig(population=20, max_evaluations=600, stagnation_generations=1000.0,
              target_fitness=1001.0)


def _service(session: Any, run_dir: Path, reuse: bool, resume: bool = False
             ) -> CoordinatorService:
    config = RunConfig(run="reuse", env="A", seed=4, gp=GP,
                       dispatch=DispatchConfig(reuse_outcomes=reuse))
    return CoordinatorService(session, config, run_dir, resume=resume)


def _fitness(tokens: tuple[str, ...]) -> float:
    """A deterministic stand-in for an evaluation."""
    return float(len(tokens) % 7)


def _round(service: CoordinatorService, sent: list[tuple[str, ...]]) -> int:
    """One request of 8 jobs and the hand-in of their results; how many came in late."""
    reply = service._on_jobs(JobRequest(worker="w1", max_jobs=8).encode())
    jobs = JobBatch.decode(reply).jobs
    # A program goes out again only while its outcome is not known: in flight, or (the
    # initial population may hold copies) asked for in the same batch.
    known = service._known
    assert known is None or not any(job.program in known for job in jobs)
    sent.extend(job.program for job in jobs)
    if not jobs:
        return 0
    results = tuple(Result(job.job_id, job.program, _fitness(job.program), moves=3)
                    for job in jobs)
    ack = Ack.decode(service._on_results(ResultBatch("w1", results).encode()))
    assert len(ack.accepted) + len(ack.late) == len(jobs) and not ack.duplicate
    return len(ack.late)


def _run(service: CoordinatorService) -> tuple[list[tuple[str, ...]], int]:
    """Rounds until the budget is spent; the programs sent out and the results late."""
    sent: list[tuple[str, ...]] = []
    late = 0
    while service.strategy.stop_reason() is None:
        late += _round(service, sent)
    return sent, late


def test_known_programs_are_told_again_without_being_sent(session: Any, tmp_path: Path) -> None:
    service = _service(session, tmp_path / "run", reuse=True)
    sent, late = _run(service)
    evaluations = service.strategy.evaluations
    assert service.reused > 0
    # (results of a batch sent out just before reused ones used up the budget come in late)
    assert len(sent) + service.reused == evaluations + late
    assert len(service.ledger.completed) == evaluations
    assert service.summary()["reused"] == service.reused
    # Every evaluation, sent out or reused, is in the result log with its known fitness.
    records = list(ResultLog.read(tmp_path / "run"))
    assert len(records) == evaluations
    assert all(r["fitness"] == _fitness(tuple(r["program"])) for r in records)
    assert sum(1 for r in records if r["worker"] == "") == service.reused


def test_without_reuse_every_evaluation_is_sent_out(session: Any, tmp_path: Path) -> None:
    service = _service(session, tmp_path / "run", reuse=False)
    sent, late = _run(service)
    assert service.reused == 0 and late == 0
    assert len(sent) == service.strategy.evaluations
    assert len(set(sent)) < len(sent)  # the population breeds copies, and they go out


def test_a_resumed_run_replays_reused_evaluations_and_knows_their_outcomes(
        session: Any, tmp_path: Path) -> None:
    service = _service(session, tmp_path / "run", reuse=True)
    for _ in range(30):
        _round(service, [])
    service._checkpoint()
    for _ in range(10):
        _round(service, [])
    since_checkpoint = list(ResultLog.read(tmp_path / "run"))
    assert any(r["worker"] == "" for r in since_checkpoint)  # reused ones among them
    resumed = _service(session, tmp_path / "run", reuse=True, resume=True)
    assert resumed.strategy.evaluations == service.strategy.evaluations
    # What it knows is what it replayed: the outcomes logged since the checkpoint.
    assert resumed._known == {tuple(r["program"]): (r["fitness"], r["moves"])
                              for r in since_checkpoint}


def test_reuse_outcomes_must_be_a_boolean() -> None:
    with pytest.raises(ConfigError, match="reuse_outcomes"):
        DispatchConfig(reuse_outcomes="yes")  # type: ignore[arg-type]


def test_held_back_outcomes_are_told_when_nothing_goes_out_to_bring_a_hand_in(
        session: Any, tmp_path: Path) -> None:
    service = _service(session, tmp_path / "run", reuse=True)
    for _ in range(5):
        _round(service, [])
    known = next(iter(service._known or {}))
    assert service._hold_back(Program(known))
    evaluations, reused = service.strategy.evaluations, service.reused
    # a request for no new jobs (a heartbeat) leases nothing: what was held back is told now
    service._on_jobs(JobRequest(worker="w1", max_jobs=0).encode())
    assert service.strategy.evaluations == evaluations + 1
    assert service.reused == reused + 1 and not service._held_back
