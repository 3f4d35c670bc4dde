"""Fixtures for the memo store: a router on loopback, stores in-process or as processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from memo_store import MemoService, MemoStorage, SpaceSpec, wait_for_store
from schemas import free_endpoint, open_session

SPACE = SpaceSpec(name="arm3.T.ideal.sim", model="arm3", world="T", calibration="ideal",
                  physical=False)
"""A simulated arm space."""
PHYSICAL = SpaceSpec(name="arm3.T.ideal.phys", model="arm3", world="T", calibration="ideal",
                     physical=True)
"""The physical arm space of the same world."""


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = free_endpoint()
    with open_session("router", listen=[endpoint]):
        yield endpoint


@pytest.fixture
def session(router: str) -> Iterator[Any]:
    with open_session("client", connect=[router]) as client:
        yield client


class InProcessStore:
    """A memo store on its own session in this process."""

    def __init__(self, endpoint: str, db: Path) -> None:
        self.endpoint = endpoint
        self.db = db
        self.session: Any = None
        self.storage: MemoStorage | None = None
        self.service: MemoService | None = None

    def start(self) -> InProcessStore:
        self.session = open_session("client", connect=[self.endpoint])
        self.storage = MemoStorage(self.db)
        self.service = MemoService(self.session, self.storage).start()
        wait_for_store(self.session)
        return self

    def stop(self) -> None:
        if self.service is not None:
            self.service.close()
            self.service = None
        if self.storage is not None:
            self.storage.close()
            self.storage = None
        if self.session is not None:
            self.session.close()
            self.session = None


@pytest.fixture
def store(router: str, tmp_path: Path) -> Iterator[InProcessStore]:
    running = InProcessStore(router, tmp_path / "memo.db").start()
    yield running
    running.stop()


class StoreProcess:
    """``evofleet memo serve`` as a child process; only this pid is ever signalled."""

    def __init__(self, endpoint: str, db: Path, log: Path) -> None:
        self.endpoint = endpoint
        self.db = db
        self.log = log
        self.process: subprocess.Popen[bytes] | None = None

    def start(self) -> StoreProcess:
        out = open(self.log, "ab")  # noqa: SIM115 - closed when the process is reaped
        self.process = subprocess.Popen(
            [sys.executable, "-m", "evofleet._cmd_memo", "serve", "--db", str(self.db),
             "--connect", self.endpoint], stdout=out, stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"})
        out.close()
        return self

    def signal(self, sig: int) -> int:
        assert self.process is not None
        os.kill(self.process.pid, sig)
        code = self.process.wait(15)
        self.process = None
        return code

    def close(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.signal(signal.SIGKILL)


@pytest.fixture
def store_process(router: str, tmp_path: Path) -> Iterator[StoreProcess]:
    process = StoreProcess(router, tmp_path / "memo.db", tmp_path / "store.log")
    yield process
    process.close()


def observation_wire(key: list[Any], obs_id: str = "r1:1", robot: str = "r1",
                     physical: bool = False, points: Any = None) -> dict[str, Any]:
    """An observation as a plain wire map (for hand-made, possibly bad, messages)."""
    return {"obs_id": obs_id, "key": key,
            "points": points if points is not None else [[160.0, 228.0], [160.0, 158.0],
                                                         [160.0, 103.0], [160.0, 63.0]],
            "hit": False, "see": True, "distance": 73.4, "robot": robot,
            "physical": physical, "time": 1_700_000_000.0}
