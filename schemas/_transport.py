"""Opening zenoh sessions the one way the project does, and its key expressions.

Tests and ``evofleet up`` run on loopback with multicast scouting off; every component takes
``--connect ENDPOINT`` (and optionally a zenoh config file) to join a fleet elsewhere.
"""

from __future__ import annotations

import json
import socket
from dataclasses import dataclass
from pathlib import Path

import zenoh

from ._errors import TransportError

__all__ = [
    "DEFAULT_ENDPOINT",
    "DEFAULT_PREFIX",
    "Keys",
    "free_endpoint",
    "open_session",
    "zenoh_config",
]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where ``evofleet up`` listens and every component connects by default."""
DEFAULT_PREFIX = "evofleet"
"""First chunk of every key expression; settable per deployment (``--prefix``)."""


@dataclass(frozen=True)
class Keys:
    """Every key expression of one deployment (see docs/protocol.md)."""

    prefix: str = DEFAULT_PREFIX
    """Deployment prefix."""

    def jobs(self, run: str) -> str:
        return f"{self.prefix}/{run}/jobs"

    def results(self, run: str) -> str:
        return f"{self.prefix}/{run}/results"

    def status(self, run: str) -> str:
        return f"{self.prefix}/{run}/status"

    def progress(self, run: str) -> str:
        return f"{self.prefix}/{run}/progress"

    def worker(self, run: str, worker: str) -> str:
        return f"{self.prefix}/{run}/workers/{worker}"

    def workers(self, run: str) -> str:
        return f"{self.prefix}/{run}/workers/*"

    def memo(self, space: str, verb: str) -> str:
        return f"{self.prefix}/memo/{space}/{verb}"

    def memo_observe(self, space: str, robot: str) -> str:
        """Where ``robot`` sends its observations: the router's ACL can bind it to one user."""
        return f"{self.prefix}/memo/{space}/observe/{robot}"

    def memo_stats(self) -> str:
        return f"{self.prefix}/memo/stats"


def zenoh_config(mode: str = "client", connect: list[str] | None = None,
                 listen: list[str] | None = None, config_file: str | None = None) -> zenoh.Config:
    """A zenoh config: from ``config_file`` if given, else defaults with scouting off."""
    try:
        if config_file:
            config = zenoh.Config.from_file(str(Path(config_file)))
        else:
            config = zenoh.Config()
            config.insert_json5("scouting/multicast/enabled", "false")
            config.insert_json5("scouting/gossip/enabled", "false")
        config.insert_json5("mode", json.dumps(mode))
        if connect:
            config.insert_json5("connect/endpoints", json.dumps(connect))
        if listen:
            config.insert_json5("listen/endpoints", json.dumps(listen))
    except zenoh.ZError as exc:
        raise TransportError(f"invalid zenoh configuration ({config_file or 'built-in'}): "
                             f"{exc}") from exc
    return config


def open_session(mode: str = "client", connect: list[str] | None = None,
                 listen: list[str] | None = None, config_file: str | None = None
                 ) -> zenoh.Session:
    """Open a session; a failure names the endpoints and the likely fix."""
    config = zenoh_config(mode, connect, listen, config_file)
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        where = ", ".join(listen or connect or ["default endpoints"])
        hint = ("is a router running there? start one with `evofleet router --listen "
                f"{(connect or [DEFAULT_ENDPOINT])[0]}`" if connect else
                "is the port already in use?")
        raise TransportError(f"cannot open a zenoh {mode} session on {where}: {exc}; "
                             f"{hint}") from exc


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A tcp endpoint on ``host`` with a port free right now (for tests and local fleets)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port = sock.getsockname()[1]
    return f"tcp/{host}:{port}"
