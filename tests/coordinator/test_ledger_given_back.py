"""A job a worker gives back is not leased to that worker again, and is to any other."""

from __future__ import annotations

from coordinator import Ledger, Outcome


def leased(ledger: Ledger, worker: str, count: int) -> list[str]:
    ids = []
    for _ in range(count):
        job_id = ledger.new_id()
        ledger.lease(job_id, ("Sp",), worker, deadline=100.0)
        ids.append(job_id)
    return ids


def test_a_given_back_job_goes_to_another_worker_never_to_the_same() -> None:
    ledger = Ledger("r")
    first, second = leased(ledger, "arm", 2)
    assert ledger.release("arm", (first,)) == 1
    assert ledger.take_queued("arm") is None  # it gave that one back: other jobs for it
    assert ledger.take_queued("sim") == (first, ("Sp",))
    ledger.lease(first, ("Sp",), "sim", deadline=100.0)
    assert ledger.settle(first, finished=False) == Outcome.ACCEPTED
    assert ledger.given_back == {}  # done: nothing kept of it
    assert second in ledger.leases


def test_jobs_given_back_keep_their_order_for_the_others() -> None:
    ledger = Ledger("r")
    a, b, c = leased(ledger, "arm", 3)
    ledger.release("arm", (a, b))
    ledger.requeue_where(worker="arm")  # c: its lease taken back, not given back
    assert ledger.take_queued("arm") == (c, ("Sp",))
    assert [ledger.take_queued("sim"), ledger.take_queued("sim")] == [(a, ("Sp",)),
                                                                      (b, ("Sp",))]


def test_a_job_given_back_by_two_workers_waits_for_a_third() -> None:
    ledger = Ledger("r")
    (job,) = leased(ledger, "arm-1", 1)
    ledger.release("arm-1", (job,))
    assert ledger.take_queued("arm-2") == (job, ("Sp",))
    ledger.lease(job, ("Sp",), "arm-2", deadline=100.0)
    ledger.release("arm-2", (job,))
    assert ledger.take_queued("arm-1") is None and ledger.take_queued("arm-2") is None
    assert ledger.take_queued("sim") == (job, ("Sp",))
