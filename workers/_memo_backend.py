"""The backend of a worker whose robot's moves cost robot time: evaluation through the memo."""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

from memo_store import MemoClient, NoPathError
from robot_agents import (
    ArmRobot,
    RobotHalted,
    RobotIOError,
    RobotStateError,
    VisionError,
    parse_world,
)
from schemas import Job, JobBatch, Keys, Program, Result

from ._backends import Backend, RobotFactory
from ._clock import RobotClock
from ._errors import EvaluationFailed
from ._memo_source import MemoSource, memo_space_for
from ._reaching import evaluate

__all__ = ["MemoBackend"]

log = logging.getLogger("evofleet.worker")


class _Bound:
    """One world's robot, its memo client and the motion source over both."""

    def __init__(self, robot: ArmRobot, client: MemoClient, source: MemoSource) -> None:
        self.robot, self.client, self.source = robot, client, source


class MemoBackend(Backend):
    """Evaluates through the shared memo store: a hit is a virtual move, a miss moves the robot.

    One robot, memo client and source per world; the client journals observations not yet
    acknowledged under ``journal_dir`` so a restarted worker replays them exactly once.
    ``space`` names the memo space instead of :func:`memo_space_for`: robots given the same
    name share it (the operator vouches that their observations are interchangeable).
    ``entry`` is how a miss's physical move enters the unknown configuration
    (:data:`workers.MEMO_ENTRIES`).

    When the robot fails underneath (:class:`robot_agents.RobotIOError`, or frames the vision
    cannot read even after its retries) the servos are stopped, the evaluation is discarded
    (nothing of it reaches the memo) and :class:`EvaluationFailed` hands the job back.
    """

    def __init__(self, session: Any, robot_factory: RobotFactory, *, keys: Keys | None = None,
                 journal_dir: Path | None = None, clock: RobotClock | None = None,
                 space: str | None = None, entry: str = "step", drain_s: float = 15.0) -> None:
        self.session = session
        self.robot_factory = robot_factory
        self.keys = keys or Keys()
        self.journal_dir = journal_dir
        self.clock = clock or RobotClock()
        self.space_override = space
        """Memo space name given by the operator, or None for the derived one."""
        self.entry = entry
        """How the physical move of a miss enters the unknown configuration."""
        self.drain_s = drain_s
        """How long :meth:`close` keeps trying to hand everything to the store, s (a store
        restarting when the run ends comes back within it; after it, the journal keeps the
        rest for the worker's next start)."""
        self._bound: dict[str, _Bound] = {}

    def bind(self, batch: JobBatch) -> _Bound:
        bound = self._bound.get(batch.world)
        if bound is None:
            robot = self.robot_factory(parse_world(batch.world, name=batch.env, path=batch.env))
            spec = memo_space_for(robot)
            if self.space_override:
                # the calibration class becomes the operator's: robots sharing the name agree
                spec = dataclasses.replace(spec, name=self.space_override,
                                           calibration=self.space_override)
            journal = self.journal_dir / f"{spec.name}.journal" if self.journal_dir else None
            client = MemoClient(self.session, spec, keys=self.keys, journal=journal)
            bound = _Bound(robot, client, MemoSource(robot, client, self.clock,
                                                     entry=self.entry))
            self._bound[batch.world] = bound
            self.space, self.physical = spec.name, spec.physical
        return bound

    def evaluate(self, batch: JobBatch, job: Job) -> Result:
        started = time.perf_counter()
        bound = self.bind(batch)
        try:
            outcome = evaluate(Program(job.program), bound.source,
                               bound.robot.world.start, batch.budget)
        except (RobotIOError, VisionError, RobotHalted) as exc:
            raise self._failed(bound, job, exc) from exc
        except NoPathError as exc:
            raise self._unreachable(bound, job, exc) from exc
        except BaseException:
            bound.robot.stop()
            bound.source.abort_evaluation()
            raise
        memo = bound.source.end_evaluation()
        robot_s = memo.robot_time_s if memo is not None else 0.0
        return Result(job_id=job.job_id, program=job.program, fitness=outcome.fitness,
                      distance=outcome.distance, moves=outcome.moves, solved=outcome.solved,
                      eval_s=time.perf_counter() - started, robot_s=robot_s)

    def sources(self) -> list[MemoSource]:
        """The motion source of each world bound so far (their counters and history)."""
        return [bound.source for bound in self._bound.values()]

    def _failed(self, bound: _Bound, job: Job, exc: Exception) -> EvaluationFailed:
        """Stop the robot, discard the evaluation; the failure that gives the job back."""
        bound.robot.stop()
        discarded = bound.source.abort_evaluation()
        moves = discarded.physical_moves + discarded.sync_moves if discarded else 0
        robot = bound.robot.describe().robot_id
        if isinstance(exc, RobotHalted):  # on purpose: not a failure of the robot
            log.info("robot %s stopped during job %s, %d move(s) of it discarded: %s", robot,
                     job.job_id, moves, exc)
            return EvaluationFailed(f"robot {robot} stopped during job {job.job_id}: {exc}",
                                    halted=True)
        log.error("robot %s failed during job %s; servos told to stop, %d move(s) of the job "
                  "discarded: %s", robot, job.job_id, moves, exc)
        return EvaluationFailed(f"robot {robot} failed during job {job.job_id} (servos told to "
                                f"stop, nothing of the job written to the memo): {exc}")

    def _unreachable(self, bound: _Bound, job: Job, exc: NoPathError) -> EvaluationFailed:
        """The memo knew no free way to where the program virtually was: discard the
        evaluation, take the robot back the way it came to the world's start (from where the
        program's own path leads on) and give the job back; the robot itself is fine."""
        bound.source.abort_evaluation()
        robot = bound.robot.describe().robot_id
        try:
            bound.source.retreat()
        except (RobotIOError, VisionError, RobotStateError, RobotHalted) as failure:
            return self._failed(bound, job, failure)
        log.warning("robot %s: job %s handed back, no known-free path: %s", robot, job.job_id,
                    exc)
        return EvaluationFailed(f"robot {robot} could not follow job {job.job_id} (nothing of "
                                f"it written to the memo): {exc}", fatal=False)

    def _drain(self, bound: _Bound) -> None:
        """Flush until the store has everything or ``drain_s`` has passed."""
        deadline = time.monotonic() + self.drain_s
        while not bound.source.flush():
            if time.monotonic() >= deadline:
                log.warning("memo store %s did not take everything within %.0f s; %d "
                            "observation(s) and the unreported counts stay in the journal "
                            "for the next start", bound.client.spec.name, self.drain_s,
                            bound.client.pending)
                return
            time.sleep(0.5)

    def close(self) -> None:
        """Hand every count and observation to the store, then release robots."""
        for bound in self._bound.values():
            try:
                self._drain(bound)
            finally:
                bound.client.close()
                bound.robot.stop()
                bound.robot.close()
        self._bound.clear()
