"""The ledger of jobs: which are queued, which are leased to whom until when, which are done.

Job ids are ``<run>.<epoch>.<serial>``: the epoch grows at every resume, so an id is never
reused even for jobs handed out after the last checkpoint of a crashed coordinator.
A result is accepted once per job id, whichever worker sends it first; every later copy is a
duplicate. Leases end at their deadline unless renewed, or when their worker's liveliness
token has been gone longer than the grace period; their jobs then go back to the queue.
A job a worker gives back (it could not evaluate it) is never leased to that worker again:
another worker takes it, and the worker that gave it back gets other jobs meanwhile.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

__all__ = ["Lease", "Ledger", "Outcome"]


@dataclass
class Lease:
    """A job out for evaluation."""

    job_id: str
    """The job's id."""
    program: tuple[str, ...]
    """Prefix tokens of the program."""
    worker: str
    """Worker holding the lease."""
    deadline: float
    """Monotonic time the lease ends unless renewed, s."""


class Outcome:
    """How a handed-in result was taken."""

    ACCEPTED = "accepted"
    DUPLICATE = "duplicate"
    LATE = "late"


class Ledger:
    """Queue, leases and completed ids of one run; not thread-safe (the service locks)."""

    def __init__(self, run: str, epoch: int = 0) -> None:
        self.run = run
        self.epoch = epoch
        self.serial = 0
        self.queue: deque[tuple[str, tuple[str, ...]]] = deque()
        self.leases: dict[str, Lease] = {}
        self.completed: set[str] = set()
        self.requeued = 0
        self.given_back: dict[str, set[str]] = {}
        """Workers that gave each open job back: it is not leased to them again."""

    def new_id(self) -> str:
        self.serial += 1
        return f"{self.run}.{self.epoch}.{self.serial}"

    def owns(self, job_id: str) -> bool:
        """True when ``job_id`` was minted by this run (in any epoch)."""
        parts = job_id.rsplit(".", 2)
        return len(parts) == 3 and parts[0] == self.run and parts[1].isdigit() \
            and parts[2].isdigit()

    def lease(self, job_id: str, program: tuple[str, ...], worker: str, deadline: float) -> None:
        self.leases[job_id] = Lease(job_id, program, worker, deadline)

    def take_queued(self, worker: str = "") -> tuple[str, tuple[str, ...]] | None:
        """The oldest requeued job that is still open and that ``worker`` has not given back,
        if any (the jobs it gave back stay queued, in order, for other workers)."""
        skipped: list[tuple[str, tuple[str, ...]]] = []
        found = None
        while self.queue:
            job_id, program = self.queue.popleft()
            if job_id in self.completed or job_id in self.leases:
                continue
            if worker in self.given_back.get(job_id, ()):
                skipped.append((job_id, program))
                continue
            found = job_id, program
            break
        self.queue.extendleft(reversed(skipped))
        return found

    def renew(self, worker: str, job_ids: tuple[str, ...], deadline: float) -> int:
        """Extend the leases ``worker`` holds among ``job_ids``; returns how many."""
        renewed = 0
        for job_id in job_ids:
            lease = self.leases.get(job_id)
            if lease is not None and lease.worker == worker:
                lease.deadline = deadline
                renewed += 1
        return renewed

    def release(self, worker: str, job_ids: tuple[str, ...]) -> int:
        """Requeue at once the leases ``worker`` gives back (its robot failed mid-job)."""
        released = 0
        for job_id in job_ids:
            lease = self.leases.get(job_id)
            if lease is not None and lease.worker == worker:
                del self.leases[job_id]
                self.queue.append((job_id, lease.program))
                self.given_back.setdefault(job_id, set()).add(worker)
                released += 1
        self.requeued += released
        return released

    def settle(self, job_id: str, finished: bool) -> str:
        """Record a result for ``job_id``; says whether to insert it."""
        if job_id in self.completed:
            return Outcome.DUPLICATE
        if finished or not self.owns(job_id):
            return Outcome.LATE
        self.completed.add(job_id)
        self.leases.pop(job_id, None)
        self.given_back.pop(job_id, None)
        return Outcome.ACCEPTED

    def requeue_where(self, expired: float | None = None, worker: str | None = None) -> int:
        """Take back leases past ``expired`` (monotonic s) or held by ``worker``."""
        taken = [lease for lease in self.leases.values()
                 if (expired is not None and lease.deadline < expired)
                 or (worker is not None and lease.worker == worker)]
        for lease in taken:
            del self.leases[lease.job_id]
            self.queue.append((lease.job_id, lease.program))
        self.requeued += len(taken)
        return len(taken)

    def workers_holding(self) -> set[str]:
        return {lease.worker for lease in self.leases.values()}

    def state(self) -> dict[str, Any]:
        """Everything open goes back to the queue on resume: leases do not survive a restart."""
        open_jobs = [[job_id, list(program)] for job_id, program in self.queue
                     if job_id not in self.completed]
        open_jobs += [[lease.job_id, list(lease.program)] for lease in self.leases.values()]
        return {"run": self.run, "epoch": self.epoch, "serial": self.serial,
                "open": open_jobs, "completed": sorted(self.completed),
                "requeued": self.requeued}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> Ledger:
        ledger = cls(state["run"], epoch=int(state["epoch"]) + 1)
        ledger.completed = set(state["completed"])
        ledger.requeued = int(state["requeued"])
        seen: set[str] = set()
        for job_id, program in state["open"]:
            if job_id not in ledger.completed and job_id not in seen:
                seen.add(job_id)
                ledger.queue.append((job_id, tuple(program)))
        return ledger
