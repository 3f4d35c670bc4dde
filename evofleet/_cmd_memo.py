"""``evofleet memo serve`` (the memo store), ``evofleet memo stats`` (its statistics) and
``evofleet memo register|unregister|robots`` (which robots may write to which space, edited
on the store's database, also while the store runs)."""

from __future__ import annotations

import argparse
import getpass
import json
import signal
import socket
import sys
import threading
import time
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from schemas import DEFAULT_PREFIX, Keys, SchemaError, TransportError, is_name
from schemas import open_session as _open_session

from ._common import ENDPOINT_HELP, VERBOSE_HELP, default_endpoint

if TYPE_CHECKING:
    from memo_store import Registration

# memo_store (numpy, SQLite) is imported inside the commands: every `evofleet` command builds
# this parser, and most never touch the store.

__all__ = ["main", "register", "register_robots", "robots", "serve", "stats",
           "unregister_robots"]


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help=f"zenoh endpoint to connect to (repeatable; default "
                             f"{ENDPOINT_HELP})")
    parser.add_argument("--zenoh-config", metavar="FILE",
                        help="zenoh configuration file (json5) instead of the built-in one; "
                             "--connect replaces its connect endpoints")
    parser.add_argument("--prefix", default=DEFAULT_PREFIX,
                        help=f"first chunk of every key expression (default {DEFAULT_PREFIX})")
    parser.add_argument("--log-file", metavar="PATH",
                        help="write the log (INFO and above) to this file instead of stderr")
    parser.add_argument("-v", "--verbose", action="count", default=0, help=VERBOSE_HELP)


def register(subparsers: Any) -> None:
    """Add the ``memo`` command (``serve``, ``stats``, ``register``, ``unregister``,
    ``robots``) to the ``evofleet`` parser."""
    memo = subparsers.add_parser("memo", help="the shared memo of robot motions",
                                 description="Run the memo store, read its statistics, or "
                                             "say which robots may write to which space.")
    commands = memo.add_subparsers(dest="memo_command",
                                   metavar="{serve,stats,register,unregister,robots}")
    commands.required = True
    server = commands.add_parser(
        "serve", help="run the memo store until SIGINT or SIGTERM",
        description="Serve the memo spaces kept in an SQLite database (WAL mode, fsynced "
                    "commits) over zenoh.")
    server.add_argument("--db", required=True, metavar="PATH",
                        help="the database file (created when missing)")
    server.add_argument("--require-registration", action="store_true",
                        help="refuse the observations of every robot not registered for their "
                             "space (`evofleet memo register`); default: any robot may write")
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
    _registry_parsers(commands)


def _registry_parsers(commands: Any) -> None:
    where = "the store's database file (the store may be running; it sees the change at once)"
    adder = commands.add_parser(
        "register", help="let robots write observations to a space",
        description="Register robots for a space in the store's database, with who did it and "
                    "when. A store run with --require-registration takes observations only "
                    "from registered robots.")
    remover = commands.add_parser(
        "unregister", help="stop taking a robot's observations for a space",
        description="Withdraw robots' registrations; what they observed stays in the memo.")
    for parser, func in ((adder, register_robots), (remover, unregister_robots)):
        parser.add_argument("--db", required=True, metavar="PATH", help=where)
        parser.add_argument("--space", required=True, help="the memo space name")
        parser.add_argument("--robot", required=True, action="append", metavar="ID",
                            help="robot id, as its observations name it (repeatable)")
        parser.set_defaults(func=func)
    adder.add_argument("--by", metavar="WHO",
                       help="who registers them, kept with the registration (default "
                            "user@host)")
    lister = commands.add_parser("robots", help="list the registered robots",
                                 description="Every registration: space, robot, who, when.")
    lister.add_argument("--db", required=True, metavar="PATH", help=where)
    lister.add_argument("--space", default="", help="only this space")
    lister.add_argument("--json", action="store_true", help="one JSON object per line")
    lister.set_defaults(func=robots)


def _operator() -> str:
    try:
        user = getpass.getuser()
    except (KeyError, OSError):  # no user name for this uid (e.g. in a container)
        user = "unknown"
    return f"{user}@{socket.gethostname().split('.')[0]}"

def _logging(args: argparse.Namespace) -> None:
    from pathlib import Path

    from ._common import setup_logging

    log_file = getattr(args, "log_file", None)
    setup_logging(getattr(args, "verbose", 0), Path(log_file) if log_file else None)


def _session(args: argparse.Namespace) -> Any:
    # A config file names its own endpoints (e.g. a TLS router): no default on top of it.
    endpoints = args.connect or ([] if args.zenoh_config else [default_endpoint()])
    return _open_session("client", connect=endpoints, config_file=args.zenoh_config)


def _fail(message: str) -> int:
    print(f"evofleet memo: {message}", file=sys.stderr)
    return 1


def serve(args: argparse.Namespace) -> int:
    """Run the store until SIGINT or SIGTERM, then close everything; the exit code."""
    from memo_store import MemoError, MemoService, MemoStorage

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
    policy = "registered robots only" if args.require_registration else "any robot"
    try:
        with _session(args) as session, MemoService(
                session, storage, Keys(args.prefix),
                require_registration=args.require_registration):
            print(f"memo store ready: {args.prefix}/memo/** from {args.db} ({policy})",
                  flush=True)
            while not stop.wait(0.5):
                pass
        print("memo store stopped", file=sys.stderr, flush=True)
    except TransportError as exc:
        return _fail(str(exc))
    finally:
        storage.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def stats(args: argparse.Namespace) -> int:
    """Print the statistics (text or ``--json``); 1 when no store answers."""
    from memo_store import MemoError, format_stats, query_stats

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


def register_robots(args: argparse.Namespace) -> int:
    """Register each ``--robot`` for ``--space``; 1 on a bad name or database."""
    from memo_store import MemoError, MemoStorage

    try:
        storage = MemoStorage(args.db)
    except MemoError as exc:
        return _fail(str(exc))
    try:
        if is_name(args.space) and args.space not in {s.name for s in storage.spaces()}:
            print(f"evofleet memo: note: no client has declared space {args.space!r} in "
                  f"{args.db} yet; check the name (`evofleet memo stats` lists the spaces)",
                  file=sys.stderr)
        for robot in args.robot:
            done, new = storage.registry.register(args.space, robot, args.by or _operator())
            print(f"{'registered' if new else 'already registered'}: robot {robot} for space "
                  f"{args.space} (by {done.by}, {_when(done)})")
    except MemoError as exc:
        return _fail(str(exc))
    finally:
        storage.close()
    return 0


def unregister_robots(args: argparse.Namespace) -> int:
    """Withdraw each ``--robot``'s registration for ``--space``; 1 if one had none."""
    from memo_store import MemoError, MemoStorage

    try:
        storage = MemoStorage(args.db)
    except MemoError as exc:
        return _fail(str(exc))
    missing = []
    try:
        for robot in args.robot:
            if storage.registry.unregister(args.space, robot):
                print(f"unregistered: robot {robot} for space {args.space}")
            else:
                missing.append(robot)
    except MemoError as exc:
        return _fail(str(exc))
    finally:
        storage.close()
    if missing:
        return _fail(f"not registered for space {args.space}: {', '.join(missing)}")
    return 0


def robots(args: argparse.Namespace) -> int:
    """Print the registrations (text or ``--json`` lines)."""
    from memo_store import MemoError, MemoStorage

    try:
        storage = MemoStorage(args.db)
    except MemoError as exc:
        return _fail(str(exc))
    try:
        found = storage.registry.robots(args.space)
    finally:
        storage.close()
    for done in found:
        if args.json:
            print(json.dumps(asdict(done), sort_keys=True))
        else:
            print(f"{done.space}  {done.robot}  by {done.by}  {_when(done)}")
    if not found and not args.json:
        print("no robot is registered" + (f" for space {args.space}" if args.space else ""),
              file=sys.stderr)
    return 0


def _when(done: Registration) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S %Z", time.localtime(done.time))


def main(argv: list[str] | None = None) -> int:
    """``python -m evofleet._cmd_memo {serve,stats,register,unregister,robots} ...``."""
    parser = argparse.ArgumentParser(prog="evofleet")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["memo", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
