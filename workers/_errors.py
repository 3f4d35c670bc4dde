"""Errors of the workers.

Exception tree::

    WorkerError              anything a worker reports on purpose
    └── EvaluationFailed     a job could not be evaluated (its robot failed); the job is given
                             back to the coordinator, never reported with a made-up fitness
"""

from __future__ import annotations

__all__ = ["EvaluationFailed", "WorkerError"]


class WorkerError(RuntimeError):
    """Base of the errors workers raise on purpose."""


class EvaluationFailed(WorkerError):
    """A backend could not evaluate a job; ``fatal`` means its robot is unusable from now on,
    ``halted`` that it was stopped on purpose (a signal, the run's end), not by a failure."""

    def __init__(self, reason: str, fatal: bool = True, halted: bool = False) -> None:
        super().__init__(reason)
        self.fatal = fatal or halted
        self.halted = halted
