"""Workers: the job loop and the program interpreters."""

from ._backends import Backend, MemoBackend, RobotFactory, SimBackend
from ._clock import RobotClock
from ._errors import EvaluationFailed, WorkerError
from ._memo_source import MEMO_ENTRIES, EvaluationMemo, MemoSource, memo_space_for
from ._reaching import (
    ON_TARGET_PX,
    SUCCESS_PX,
    ArmBody,
    Evaluation,
    GeometrySource,
    MotionSource,
    compile_program,
    evaluate,
    fitness_of,
)
from ._worker import Worker, WorkerConfig, default_worker_id

__all__ = [
    "MEMO_ENTRIES",
    "ON_TARGET_PX",
    "SUCCESS_PX",
    "ArmBody",
    "Backend",
    "Evaluation",
    "EvaluationFailed",
    "EvaluationMemo",
    "GeometrySource",
    "MemoBackend",
    "MemoSource",
    "MotionSource",
    "RobotClock",
    "RobotFactory",
    "SimBackend",
    "Worker",
    "WorkerConfig",
    "WorkerError",
    "compile_program",
    "default_worker_id",
    "evaluate",
    "fitness_of",
    "memo_space_for",
]
