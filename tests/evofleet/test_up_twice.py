"""`make up` twice in a row: the port check does not trip on the first fleet's closed
connections (TIME_WAIT), which do not keep the router from listening either.

The Makefile's own `up` command runs, moved to a port this test chose by EVOFLEET_ENDPOINT
(the same code path as the default port: never the fixed 7447, which others may be using).
"""

from __future__ import annotations

import os
import re
import shlex
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from evofleet._up import _port_free
from schemas import free_endpoint

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]


def make_up_command() -> list[str]:
    """The Makefile's `up` recipe, with its $(BIN) the interpreter's environment."""
    recipe = re.search(r"^up:.*\n\t(.+)$", (ROOT / "Makefile").read_text(), re.M)
    assert recipe is not None
    argv = shlex.split(recipe.group(1))
    assert argv[0] == "$(BIN)/evofleet"
    return [str(Path(sys.executable).with_name("evofleet")), *argv[1:]]


def leave_time_wait(port: int) -> None:
    """A connection on ``port`` that the listening side closed first: that side's socket stays
    in TIME_WAIT on ``port`` for a minute, as a router's do after a fleet ends."""
    with socket.socket() as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", port))
        server.listen()
        with socket.create_connection(("127.0.0.1", port)) as client:
            accepted, _ = server.accept()
            accepted.close()  # the server side closes first
            client.recv(1)


def plain_bind_fails(port: int) -> bool:
    with socket.socket() as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def test_make_up_twice_in_a_row(tmp_path: Path) -> None:
    endpoint = free_endpoint()
    port = int(endpoint.rsplit(":", 1)[1])
    leave_time_wait(port)
    assert plain_bind_fails(port)  # what the check did before: it took this for a fleet
    assert _port_free(endpoint)
    env = {**os.environ, "EVOFLEET_ENDPOINT": endpoint}
    for attempt in (1, 2):
        done = subprocess.run(make_up_command(), cwd=tmp_path,
                              env=env, capture_output=True, text=True, timeout=180)
        assert done.returncode == 0, (attempt, done.stderr[-2000:])
        assert "is in use" not in done.stderr


def test_a_port_a_router_listens_on_is_in_use(tmp_path: Path) -> None:
    endpoint = free_endpoint()
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", int(endpoint.rsplit(":", 1)[1])))
        listener.listen()
        assert not _port_free(endpoint)
        done = subprocess.run(make_up_command(), cwd=tmp_path, timeout=60,
                              env={**os.environ, "EVOFLEET_ENDPOINT": endpoint},
                              capture_output=True, text=True)
    assert done.returncode == 2 and f"{endpoint} is in use" in done.stderr
    assert not (tmp_path / "runs").exists()
