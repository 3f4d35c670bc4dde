"""What a worker evaluates jobs with: a backend turns one job of a batch into a result."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod

from robot_agents import ArmGeometry, parse_world
from schemas import Job, JobBatch, Program, Result

from ._reaching import GeometrySource, evaluate

__all__ = ["Backend", "SimBackend"]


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
    """The ideal simulated arm; one cached geometry per world text."""

    def __init__(self) -> None:
        self._geometries: dict[str, ArmGeometry] = {}

    def geometry(self, batch: JobBatch) -> ArmGeometry:
        geometry = self._geometries.get(batch.world)
        if geometry is None:
            geometry = ArmGeometry(parse_world(batch.world, name=batch.env, path=batch.env))
            self._geometries[batch.world] = geometry
        return geometry

    def evaluate(self, batch: JobBatch, job: Job) -> Result:
        started = time.perf_counter()
        geometry = self.geometry(batch)
        outcome = evaluate(Program.from_tokens(job.program), GeometrySource(geometry),
                           geometry.world.start, batch.budget)
        return Result(job_id=job.job_id, program=job.program, fitness=outcome.fitness,
                      distance=outcome.distance, moves=outcome.moves, solved=outcome.solved,
                      eval_s=time.perf_counter() - started)
