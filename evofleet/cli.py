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
_COMMAND_MODULES = ("evofleet._cmd_fleet", "evofleet._cmd_memo", "evofleet._cmd_emulate",
                    "evofleet._cmd_agent")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evofleet",
        description="Distributed, asynchronous evolution of robot control programs over zenoh.")
    parser.add_argument("--version", action="version", version=f"evofleet {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in _COMMAND_MODULES:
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
    parser = build_parser()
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
