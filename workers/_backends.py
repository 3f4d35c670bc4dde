"""What a worker evaluates jobs with: a backend turns one job of a batch into a result."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Callable

from robot_agents import (
    ArmGeometry,
    ArmRobot,
    World,
    parse_world,
)
from schemas import Job, JobBatch, Program, Result

from ._reaching import Evaluation, GeometrySource, evaluate

__all__ = ["Backend", "RobotFactory", "SimBackend"]


class Backend(ABC):
    """Evaluates the jobs of a batch on one robot (simulated, memoized or physical)."""

    task = "reaching"
    space = ""
    physical = False

    @abstractmethod
    def evaluate(self, batch: JobBatch, job: Job) -> Result:
        """Run one job's program once and report the outcome."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release robots and connections."""


class SimBackend(Backend):
    """The ideal simulated arm; one cached geometry and motion source per world text, so the
    interpreter's terminals are made once per world, not once per job.

    The ideal arm is deterministic, so a program evaluated before in the same world with the
    same budget has the same outcome: the latest ``memory`` outcomes are kept and reused (a
    third of a steady-state run's children are copies of programs already evaluated, by
    reproduction or by a crossover that swaps equal subtrees). ``memory=0`` turns it off."""

    def __init__(self, memory: int = 20_000) -> None:
        self._sources: dict[str, GeometrySource] = {}
        self._memory = memory
        self._outcomes: OrderedDict[tuple[str, int, tuple[str, ...]], Evaluation] = (
            OrderedDict())
        self.reused = 0
        """Evaluations answered from the kept outcomes."""

    def geometry(self, batch: JobBatch) -> ArmGeometry:
        return self.source(batch).geometry

    def source(self, batch: JobBatch) -> GeometrySource:
        source = self._sources.get(batch.world)
        if source is None:
            world = parse_world(batch.world, name=batch.env, path=batch.env)
            source = GeometrySource(ArmGeometry(world))
            self._sources[batch.world] = source
        return source

    def evaluate(self, batch: JobBatch, job: Job) -> Result:
        started = time.perf_counter()
        outcome = self._outcome(batch, job)
        return Result(job_id=job.job_id, program=job.program, fitness=outcome.fitness,
                      distance=outcome.distance, moves=outcome.moves, solved=outcome.solved,
                      eval_s=time.perf_counter() - started)

    def _outcome(self, batch: JobBatch, job: Job) -> Evaluation:
        key = (batch.world, batch.budget, job.program)
        outcome = self._outcomes.get(key)
        if outcome is not None:
            self._outcomes.move_to_end(key)
            self.reused += 1
            return outcome
        source = self.source(batch)
        # JobBatch.decode validated the program: no second pass over its tokens.
        outcome = evaluate(Program(job.program), source, source.geometry.world.start,
                           batch.budget)
        if self._memory:
            self._outcomes[key] = outcome
            if len(self._outcomes) > self._memory:
                self._outcomes.popitem(last=False)
        return outcome


RobotFactory = Callable[[World], ArmRobot]
"""Makes the robot that works in a world (a SimArm on-line, a PhysicalArm on hardware)."""
