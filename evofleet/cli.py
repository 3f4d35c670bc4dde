"""The ``evofleet`` command: one sub-command per component, plus ``up`` for a local fleet."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from . import __version__

__all__ = ["build_parser", "main"]

# Each module adds its sub-commands with register(subparsers) and keeps heavy imports
# (OpenCV, pyserial, ...) inside its command functions, so `evofleet status` starts fast.
_MODULE_OF = {
    **dict.fromkeys(("router", "coordinator", "worker", "status", "eval", "up"),
                    "evofleet._cmd_fleet"),
    "memo": "evofleet._cmd_memo",
    "emulate": "evofleet._cmd_emulate",
    "agent": "evofleet._cmd_agent",
}
"""The module that registers each sub-command (a test checks it against the parser)."""
_COMMAND_MODULES = tuple(dict.fromkeys(_MODULE_OF.values()))


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The whole parser, or with ``argv`` naming a known command only that command's module
    imported: every process of a local fleet starts with this, and the others' imports are
    work it would throw away."""
    parser = argparse.ArgumentParser(
        prog="evofleet",
        description="Distributed, asynchronous evolution of robot control programs over zenoh.")
    parser.add_argument("--version", action="version", version=f"evofleet {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    command = next((a for a in argv or () if not a.startswith("-")), None)
    modules = (_MODULE_OF[command],) if command in _MODULE_OF else _COMMAND_MODULES
    for name in modules:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    # The fleet's processes do no linear algebra, yet numpy's OpenBLAS starts a thread per
    # core at import: three interpreters starting at once on two cores spend a third of their
    # import time on it. Set before numpy is imported, inherited by the children.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # the user gets the reason, not a traceback
        from ._errors import user_facing

        message = user_facing(exc)
        if message is None:
            raise
        print(f"evofleet {args.command}: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
