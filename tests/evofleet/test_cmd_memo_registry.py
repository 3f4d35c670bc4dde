"""`evofleet memo register|unregister|robots` and `evofleet memo serve --require-registration`."""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from evofleet import _cmd_memo
from evofleet.cli import build_parser
from memo_store import MemoClient, MemoRequestError, SpaceSpec, wait_for_store
from schemas import free_endpoint, open_session

SPACE = SpaceSpec(name="arm3.T.lab.phys", model="arm3", world="T", calibration="lab",
                  physical=True)
UNIT = Path(__file__).resolve().parents[2] / "deploy" / "systemd" / "evofleet-memo.service"


def _memo(*argv: str) -> int:
    return _cmd_memo.main(list(argv))


def test_the_registry_commands_parse() -> None:
    parser = build_parser()
    adding = parser.parse_args(["memo", "register", "--db", "m.db", "--space", SPACE.name,
                                "--robot", "arm1", "--robot", "arm2", "--by", "alice"])
    assert adding.func is _cmd_memo.register_robots
    assert (adding.robot, adding.by, adding.space) == (["arm1", "arm2"], "alice", SPACE.name)
    removing = parser.parse_args(["memo", "unregister", "--db", "m.db", "--space", SPACE.name,
                                  "--robot", "arm1"])
    assert removing.func is _cmd_memo.unregister_robots
    listing = parser.parse_args(["memo", "robots", "--db", "m.db"])
    assert listing.func is _cmd_memo.robots and listing.space == ""
    assert not parser.parse_args(["memo", "serve", "--db", "m.db"]).require_registration
    for missing in (["memo", "register", "--db", "m.db", "--space", SPACE.name],
                    ["memo", "register", "--db", "m.db", "--robot", "arm1"],
                    ["memo", "robots"]):
        with pytest.raises(SystemExit):
            parser.parse_args(missing)


def test_register_list_and_unregister_on_the_database(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    db = str(tmp_path / "memo.db")
    assert _memo("register", "--db", db, "--space", SPACE.name, "--robot", "arm1",
                 "--robot", "arm2", "--by", "alice@lab") == 0
    out = capsys.readouterr()
    assert out.out.count("registered: robot") == 2
    assert "no client has declared space" in out.err  # a typo would show here
    assert _memo("register", "--db", db, "--space", SPACE.name, "--robot", "arm1",
                 "--by", "bob@lab") == 0
    assert "already registered: robot arm1" in capsys.readouterr().out
    assert _memo("robots", "--db", db, "--json") == 0
    listed = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["space"], r["robot"], r["by"]) for r in listed] == [
        (SPACE.name, "arm1", "alice@lab"), (SPACE.name, "arm2", "alice@lab")]
    assert _memo("unregister", "--db", db, "--space", SPACE.name, "--robot", "arm2") == 0
    capsys.readouterr()
    assert _memo("robots", "--db", db, "--space", SPACE.name) == 0
    text = capsys.readouterr().out
    assert "arm1" in text and "arm2" not in text


def test_the_registry_commands_refuse_with_a_reason(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    db = str(tmp_path / "memo.db")
    assert _memo("register", "--db", db, "--space", SPACE.name, "--robot", "arm/1") == 1
    assert "robot 'arm/1' is not a name" in capsys.readouterr().err
    assert _memo("unregister", "--db", db, "--space", SPACE.name, "--robot", "arm1") == 1
    assert "not registered for space" in capsys.readouterr().err
    (tmp_path / "junk.db").write_bytes(b"not a database" * 100)
    assert _memo("robots", "--db", str(tmp_path / "junk.db")) == 1
    assert "cannot open the memo database" in capsys.readouterr().err


def test_the_shipped_memo_unit_requires_registration() -> None:
    lines = UNIT.read_text().replace("\\\n", " ").splitlines()
    command = shlex.split(next(line for line in lines if line.startswith("ExecStart=")))
    args = build_parser().parse_args(command[1:])
    assert args.func is _cmd_memo.serve and args.require_registration


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = free_endpoint()
    with open_session("router", listen=[endpoint]):
        yield endpoint


@pytest.mark.integration
def test_a_served_store_takes_a_robot_once_it_is_registered(router: str, tmp_path: Path) -> None:
    db = tmp_path / "memo.db"
    store = subprocess.Popen(
        [sys.executable, "-m", "evofleet.cli", "memo", "serve", "--db", str(db), "--connect",
         router, "--require-registration"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        with open_session("client", connect=[router]) as session:
            wait_for_store(session)
            with MemoClient(session, SPACE) as client:
                seen = client.new_observation((1, 2, 3), [(1.0, 2.0)] * 4, False, True, 9.0,
                                              "arm1", physical=True)
                with pytest.raises(MemoRequestError, match=f"memo register --db {db}"):
                    client.record(seen)
                assert _memo("register", "--db", str(db), "--space", SPACE.name,
                             "--robot", "arm1") == 0
                assert client.flush() and client.pending == 0
    finally:
        store.send_signal(signal.SIGTERM)
        output = store.communicate(timeout=15)[0].decode()
    assert store.returncode == 0, output
    assert "registered robots only" in output
