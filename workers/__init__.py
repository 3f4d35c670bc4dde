"""Workers: the job loop and the program interpreters.

The memo-backed part (:class:`MemoBackend`, :class:`MemoSource`, ...) is imported on first
use: a simulated worker never needs the memo client, and it is a tenth of its start.
"""

from typing import TYPE_CHECKING, Any

from ._backends import Backend, RobotFactory, SimBackend
from ._clock import RobotClock
from ._errors import EvaluationFailed, WorkerError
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

if TYPE_CHECKING:
    from ._memo_backend import MemoBackend
    from ._memo_source import MEMO_ENTRIES, EvaluationMemo, MemoSource, memo_space_for

_LAZY = {"MemoBackend": "._memo_backend", "MEMO_ENTRIES": "._memo_source",
                 "EvaluationMemo": "._memo_source", "MemoSource": "._memo_source",
                 "memo_space_for": "._memo_source"}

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


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(_LAZY[name], __name__), name)
    globals()[name] = value
    return value
