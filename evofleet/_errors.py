"""Which errors the command line reports as a one-line reason instead of a traceback."""

from __future__ import annotations

__all__ = ["user_facing"]


def user_facing(exc: BaseException) -> str | None:
    from coordinator import CoordinatorError
    from robot_agents import RobotError
    from schemas import SchemaError, TransportError

    expected: tuple[type[BaseException], ...] = (SchemaError, TransportError, RobotError,
                                                 CoordinatorError, FileNotFoundError)
    try:
        from memo_store import MemoError

        expected += (MemoError,)
    except ImportError:
        pass
    return str(exc) if isinstance(exc, expected) else None
