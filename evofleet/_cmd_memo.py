"""``evofleet memo serve`` (the memo store) and ``evofleet memo stats`` (its statistics)."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
from typing import Any

from memo_store import (
    MemoError,
    MemoService,
    MemoStorage,
    format_stats,
    query_stats,
)
from schemas import DEFAULT_ENDPOINT, DEFAULT_PREFIX, Keys, SchemaError, TransportError, is_name
from schemas import open_session as _open_session

__all__ = ["main", "register", "serve", "stats"]


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help=f"zenoh endpoint to connect to (repeatable; default "
                             f"{DEFAULT_ENDPOINT})")
    parser.add_argument("--zenoh-config", "--config", dest="config", metavar="FILE",
                        help="zenoh configuration file (json5) instead of the built-in one; "
                             "--connect replaces its connect endpoints")
    parser.add_argument("--prefix", default=DEFAULT_PREFIX,
                        help=f"first chunk of every key expression (default {DEFAULT_PREFIX})")
    parser.add_argument("--log-file", metavar="PATH", help="also write the log to this file")
    parser.add_argument("--log-level", default="INFO",
                        choices=["DEBUG", "INFO", "WARNING", "ERROR"], help="log level")


def register(subparsers: Any) -> None:
    """Add the ``memo`` command (``serve``, ``stats``) to the ``evofleet`` parser."""
    memo = subparsers.add_parser("memo", help="the shared memo of robot motions",
                                 description="Run the memo store or read its statistics.")
    commands = memo.add_subparsers(dest="memo_command", metavar="{serve,stats}")
    commands.required = True
    server = commands.add_parser(
        "serve", help="run the memo store until SIGINT or SIGTERM",
        description="Serve the memo spaces kept in an SQLite database (WAL mode, fsynced "
                    "commits) over zenoh.")
    server.add_argument("--db", required=True, metavar="PATH",
                        help="the database file (created when missing)")
    _add_common(server)
    server.set_defaults(func=serve)
    reader = commands.add_parser(
        "stats", help="print the memo statistics, per space and in total",
        description="Look-ups, hits, misses, recall, entries, memory used, moves, robot time, "
                    "estimated time without the memo and speed-up.")
    reader.add_argument("--space", help="only this space")
    reader.add_argument("--json", action="store_true", help="print the statistics object")
    reader.add_argument("--timeout", type=float, default=5.0, metavar="S",
                        help="seconds to wait for the store (default 5)")
    _add_common(reader)
    reader.set_defaults(func=stats)


def _logging(args: argparse.Namespace) -> None:
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if getattr(args, "log_file", None):
        handlers.append(logging.FileHandler(args.log_file))
    logging.basicConfig(level=getattr(args, "log_level", "INFO"), handlers=handlers,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s", force=True)


def _session(args: argparse.Namespace) -> Any:
    # A config file names its own endpoints (e.g. a TLS router): no default on top of it.
    endpoints = args.connect or ([] if args.config else [DEFAULT_ENDPOINT])
    return _open_session("client", connect=endpoints, config_file=args.config)


def _fail(message: str) -> int:
    print(f"evofleet memo: {message}", file=sys.stderr)
    return 1


def serve(args: argparse.Namespace) -> int:
    """Run the store until SIGINT or SIGTERM, then close everything; the exit code."""
    _logging(args)
    if not is_name(args.prefix):
        return _fail(f"--prefix {args.prefix!r} must be letters, digits, '-', '_' or '.'")
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        storage = MemoStorage(args.db)
    except MemoError as exc:
        return _fail(str(exc))
    try:
        with _session(args) as session, MemoService(session, storage, Keys(args.prefix)):
            print(f"memo store ready: {args.prefix}/memo/** from {args.db}", flush=True)
            while not stop.wait(0.5):
                pass
        logging.getLogger("memo_store").info("memo store stopped")
    except TransportError as exc:
        return _fail(str(exc))
    finally:
        storage.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def stats(args: argparse.Namespace) -> int:
    """Print the statistics (text or ``--json``); 1 when no store answers."""
    try:
        with _session(args) as session:
            body = query_stats(session, Keys(args.prefix), args.space, timeout_s=args.timeout)
    except (MemoError, TransportError, SchemaError) as exc:
        return _fail(str(exc))
    if args.json:
        print(json.dumps(body, indent=2, sort_keys=True))
    else:
        print(format_stats(body))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m evofleet._cmd_memo {serve,stats} ...``."""
    parser = argparse.ArgumentParser(prog="evofleet")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["memo", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
