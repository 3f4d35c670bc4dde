"""The ledger of jobs on explicit times: a lease ends only once its deadline has passed, only its
holder renews or releases it, a result is taken once (the first to come in wins), and a restored
ledger holds every open job once and never mints an id it minted before."""

from __future__ import annotations

import math

import msgpack
import pytest

from coordinator import Ledger, Outcome

RUN = "r"
PROGRAM = ("Sp",)
OTHER = ("IF", "Sp", "Sp")
JUST_AFTER = math.nextafter(10.0, math.inf)
"""The first instant past a deadline of 10.0 s."""


def _leased(ledger: Ledger, count: int, worker: str = "w1", deadline: float = 10.0,
            program: tuple[str, ...] = PROGRAM) -> list[str]:
    job_ids = [ledger.new_id() for _ in range(count)]
    for job_id in job_ids:
        ledger.lease(job_id, program, worker, deadline)
    return job_ids


def _through_a_checkpoint(ledger: Ledger) -> Ledger:
    """The ledger as a resumed coordinator has it: its state packed as in a checkpoint."""
    state = msgpack.unpackb(msgpack.packb(ledger.state(), use_bin_type=True), raw=False)
    return Ledger.from_state(state)


# ------------------------------------------------------------------ expiry
def test_a_lease_is_held_up_to_its_deadline_and_requeued_just_after() -> None:
    ledger = Ledger(RUN)
    [job_id] = _leased(ledger, 1, deadline=10.0)
    assert ledger.requeue_where(expired=9.0) == 0
    assert ledger.requeue_where(expired=10.0) == 0  # the deadline itself is still in the term
    assert ledger.leases[job_id].worker == "w1" and ledger.requeued == 0
    assert ledger.requeue_where(expired=JUST_AFTER) == 1
    assert ledger.leases == {} and ledger.requeued == 1
    assert ledger.take_queued() == (job_id, PROGRAM)
    assert ledger.take_queued() is None


def test_leases_end_one_by_one_as_their_deadlines_pass_oldest_first_in_the_queue() -> None:
    ledger = Ledger(RUN)
    first, second, third = (_leased(ledger, 1, deadline=d)[0] for d in (5.0, 10.0, 15.0))
    assert ledger.requeue_where(expired=12.0) == 2
    assert list(ledger.leases) == [third]
    assert [ledger.take_queued(), ledger.take_queued()] == [(first, PROGRAM), (second, PROGRAM)]
    assert ledger.requeue_where(expired=12.0) == 0  # nothing is taken back twice
    assert ledger.requeued == 2


def test_no_deadline_and_no_worker_takes_nothing_back() -> None:
    ledger = Ledger(RUN)
    _leased(ledger, 3, deadline=0.0)
    assert ledger.requeue_where() == 0
    assert len(ledger.leases) == 3


# ------------------------------------------------------------------ renewal and release
def test_only_the_holder_renews_a_lease() -> None:
    ledger = Ledger(RUN)
    job_ids = _leased(ledger, 2, worker="w1", deadline=10.0)
    assert ledger.renew("w2", tuple(job_ids), 40.0) == 0  # another worker's heartbeat
    assert {lease.deadline for lease in ledger.leases.values()} == {10.0}
    assert ledger.renew("w1", (job_ids[0], "r.0.99"), 40.0) == 1  # an unknown id is skipped
    assert ledger.requeue_where(expired=JUST_AFTER) == 1
    assert list(ledger.leases) == [job_ids[0]]
    assert ledger.requeue_where(expired=40.0) == 0
    assert ledger.requeue_where(expired=math.nextafter(40.0, math.inf)) == 1


def test_a_renewal_of_a_taken_back_job_does_not_lease_it_again() -> None:
    ledger = Ledger(RUN)
    [job_id] = _leased(ledger, 1, worker="w1", deadline=10.0)
    ledger.requeue_where(expired=JUST_AFTER)
    assert ledger.renew("w1", (job_id,), 40.0) == 0  # a heartbeat that came too late
    assert ledger.leases == {}
    assert ledger.take_queued() == (job_id, PROGRAM)


def test_a_released_job_is_requeued_at_once_by_its_holder_only() -> None:
    ledger = Ledger(RUN)
    first, second = _leased(ledger, 2, worker="w1", deadline=10.0)
    assert ledger.release("w2", (first, second)) == 0
    assert len(ledger.leases) == 2 and ledger.requeued == 0
    assert ledger.release("w1", (first,)) == 1  # before its deadline
    assert list(ledger.leases) == [second] and ledger.requeued == 1
    assert ledger.release("w1", (first,)) == 0  # given back once
    assert ledger.take_queued() == (first, PROGRAM)
    assert ledger.requeue_where(expired=JUST_AFTER) == 1  # the other one still ran out
    assert ledger.requeued == 2


def test_the_jobs_of_a_vanished_worker_all_return_and_no_others() -> None:
    ledger = Ledger(RUN)
    gone = _leased(ledger, 2, worker="w1", deadline=50.0)
    kept = _leased(ledger, 1, worker="w2", deadline=50.0)
    assert ledger.workers_holding() == {"w1", "w2"}
    assert ledger.requeue_where(worker="w1") == 2
    assert list(ledger.leases) == kept and ledger.workers_holding() == {"w2"}
    assert [ledger.take_queued(), ledger.take_queued()] == [(job_id, PROGRAM) for job_id in gone]


# ------------------------------------------------------------------ results
def test_a_result_is_accepted_once_and_every_copy_is_a_duplicate() -> None:
    ledger = Ledger(RUN)
    [job_id] = _leased(ledger, 1)
    assert ledger.settle(job_id, finished=False) == Outcome.ACCEPTED
    assert ledger.leases == {} and ledger.completed == {job_id}
    assert ledger.settle(job_id, finished=False) == Outcome.DUPLICATE
    assert ledger.settle(job_id, finished=True) == Outcome.DUPLICATE  # still the same result
    assert ledger.requeue_where(expired=JUST_AFTER) == 0  # a settled job never expires


@pytest.mark.parametrize("job_id", ["other.0.1", "r.x.1", "r.0", "r.0.1.2x", "nonsense"])
def test_results_for_jobs_this_run_never_minted_are_late(job_id: str) -> None:
    ledger = Ledger(RUN)
    assert ledger.settle(job_id, finished=False) == Outcome.LATE
    assert ledger.completed == set()


def test_a_result_after_the_run_is_decided_is_late_and_not_counted() -> None:
    ledger = Ledger(RUN)
    [job_id] = _leased(ledger, 1)
    assert ledger.settle(job_id, finished=True) == Outcome.LATE
    assert ledger.completed == set()


def test_the_first_result_of_a_job_leased_twice_wins() -> None:
    """A worker late past its lease still hands in first: its result is taken, and the copy
    from the worker the job went to next is a duplicate."""
    ledger = Ledger(RUN)
    [job_id] = _leased(ledger, 1, worker="slow", deadline=10.0)
    ledger.requeue_where(expired=JUST_AFTER)
    queued = ledger.take_queued()
    assert queued == (job_id, PROGRAM)
    ledger.lease(job_id, PROGRAM, "fast", 40.0)
    assert ledger.settle(job_id, finished=False) == Outcome.ACCEPTED  # the slow one's
    assert ledger.leases == {}  # the fast one holds it no longer
    assert ledger.settle(job_id, finished=False) == Outcome.DUPLICATE  # the fast one's


def test_a_requeued_job_settled_meanwhile_is_not_handed_out_again() -> None:
    ledger = Ledger(RUN)
    first, second = _leased(ledger, 2, deadline=10.0)
    ledger.requeue_where(expired=JUST_AFTER)
    assert ledger.settle(first, finished=False) == Outcome.ACCEPTED
    assert ledger.take_queued() == (second, PROGRAM)
    assert ledger.take_queued() is None


# ------------------------------------------------------------------ restore
def test_a_restored_ledger_requeues_every_open_job_once_and_keeps_the_completed() -> None:
    ledger = Ledger(RUN)
    out, requeued, settled_late = _leased(ledger, 3, deadline=10.0)
    later = _leased(ledger, 1, deadline=50.0, program=OTHER)[0]
    done = _leased(ledger, 1, deadline=50.0)[0]
    ledger.requeue_where(expired=JUST_AFTER)  # out, requeued and settled_late go back
    assert ledger.take_queued() == (out, PROGRAM)
    ledger.lease(out, PROGRAM, "w2", 50.0)  # out again, to another worker
    for job_id in (settled_late, done):
        assert ledger.settle(job_id, finished=False) == Outcome.ACCEPTED

    restored = _through_a_checkpoint(ledger)
    assert restored.leases == {}  # leases do not survive a restart
    assert list(restored.queue) == [(requeued, PROGRAM), (later, OTHER), (out, PROGRAM)]
    assert restored.completed == {settled_late, done}
    assert restored.requeued == ledger.requeued == 3
    assert restored.settle(done, finished=False) == Outcome.DUPLICATE
    assert restored.settle(later, finished=False) == Outcome.ACCEPTED  # an old worker's
    assert [restored.take_queued(), restored.take_queued(), restored.take_queued()] == \
        [(requeued, PROGRAM), (out, PROGRAM), None]


def test_a_restored_ledger_drops_repeated_and_completed_open_jobs() -> None:
    state = {"run": RUN, "epoch": 2, "serial": 9, "requeued": 4,
             "completed": ["r.2.3"],
             "open": [["r.2.1", ["Sp"]], ["r.2.3", ["Sp"]], ["r.2.1", ["Sp"]],
                      ["r.1.7", ["IF", "Sp", "Sp"]], ["r.2.1", ["Sp"]]]}
    restored = Ledger.from_state(state)
    assert list(restored.queue) == [("r.2.1", PROGRAM), ("r.1.7", OTHER)]
    assert restored.completed == {"r.2.3"} and restored.requeued == 4


def test_job_ids_are_never_minted_twice_across_resumes() -> None:
    ledger = Ledger(RUN)
    minted = {ledger.new_id() for _ in range(5)}
    for _ in range(3):  # three crashes and resumes, without a checkpoint in between
        ledger = _through_a_checkpoint(ledger)
        fresh = {ledger.new_id() for _ in range(5)}
        assert not fresh & minted
        minted |= fresh
    assert len(minted) == 20
    assert all(ledger.owns(job_id) for job_id in minted)
    assert not Ledger("r2").owns(next(iter(minted)))
