"""Workers: the job loop and the program interpreters."""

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

__all__ = [
    "ON_TARGET_PX",
    "SUCCESS_PX",
    "ArmBody",
    "Evaluation",
    "GeometrySource",
    "MotionSource",
    "compile_program",
    "evaluate",
    "fitness_of",
]
