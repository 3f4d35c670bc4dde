"""Options every component shares, and small helpers for the commands."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import zenoh

from schemas import DEFAULT_ENDPOINT, DEFAULT_PREFIX, Keys, open_session

__all__ = ["ENDPOINT_ENV", "ENDPOINT_HELP", "VERBOSE_HELP", "add_zenoh_options", "connect",
           "default_endpoint", "install_stop_handlers", "keys_of", "setup_logging"]

ENDPOINT_ENV = "EVOFLEET_ENDPOINT"
"""Environment variable naming the router endpoint of commands given none."""
ENDPOINT_HELP = f"${ENDPOINT_ENV}, else {DEFAULT_ENDPOINT}"
"""What the default endpoint is, for help texts."""

VERBOSE_HELP = "log to stderr: -v INFO, -vv DEBUG (default: warnings only)"
"""Help of every command's ``-v``."""


def default_endpoint() -> str:
    """The router endpoint a command listens on or joins when given none: ``$EVOFLEET_ENDPOINT``
    when set (one place to move a whole fleet to another port), else ``DEFAULT_ENDPOINT``."""
    return os.environ.get(ENDPOINT_ENV) or DEFAULT_ENDPOINT


def add_zenoh_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("zenoh")
    group.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help=f"router endpoint to join (repeatable; default {ENDPOINT_HELP})")
    group.add_argument("--zenoh-config", metavar="FILE",
                       help="a zenoh JSON5 config file (TLS, credentials, ...); --connect "
                       "replaces its connect endpoints")
    group.add_argument("--prefix", default=DEFAULT_PREFIX,
                       help=f"key expression prefix of the deployment (default {DEFAULT_PREFIX})")


def connect(args: argparse.Namespace) -> zenoh.Session:
    endpoints = args.connect or ([] if args.zenoh_config else [default_endpoint()])
    return open_session("client", connect=endpoints, config_file=args.zenoh_config)


def keys_of(args: argparse.Namespace) -> Keys:
    return Keys(prefix=args.prefix)


def setup_logging(verbose: int = 0, log_file: Path | None = None) -> None:
    level = logging.DEBUG if verbose > 1 else logging.INFO if verbose else logging.WARNING
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file is not None:
        log_file.parent.mkdir(parents=True, exist_ok=True)
        handlers = [logging.FileHandler(log_file)]
        level = min(level, logging.INFO)
    logging.basicConfig(level=level, handlers=handlers, force=True,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")


def install_stop_handlers(stop: Callable[[], None]) -> threading.Event:
    """Call ``stop`` on SIGINT/SIGTERM (once); returns an event set when a signal came."""
    event = threading.Event()

    def handler(signum: int, frame: object) -> None:
        del signum, frame
        if not event.is_set():
            event.set()
            stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return event
