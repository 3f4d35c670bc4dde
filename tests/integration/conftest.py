"""Fixtures for tests on a real zenoh router over loopback, with components as processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pytest

from evofleet._processfleet import UNREACHABLE_WORLD
from schemas import Status, free_endpoint, open_session

HARD_WORLD = UNREACHABLE_WORLD


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = free_endpoint()
    with open_session("router", listen=[endpoint]):
        yield endpoint


class Processes:
    """CLI components started as processes; only these are ever signalled, by pid."""

    def __init__(self, endpoint: str, tmp: Path) -> None:
        self.endpoint = endpoint
        self.tmp = tmp
        self.started: list[subprocess.Popen[bytes]] = []

    def start(self, name: str, *argv: str) -> subprocess.Popen[bytes]:
        log = open(self.tmp / f"{name}.out", "ab")  # noqa: SIM115 - closed with the process
        process = subprocess.Popen(
            [sys.executable, "-m", "evofleet.cli", *argv, "--connect", self.endpoint,
             "--log-file", str(self.tmp / f"{name}.log")],
            stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.started.append(process)
        return process

    def kill(self, process: subprocess.Popen[bytes], sig: int = signal.SIGKILL) -> None:
        os.kill(process.pid, sig)
        if sig in (signal.SIGKILL, signal.SIGTERM):
            process.wait(10)

    def close(self) -> None:
        for process in self.started:
            if process.poll() is None:
                os.kill(process.pid, signal.SIGKILL)
                process.wait(10)


@pytest.fixture
def procs(router: str, tmp_path: Path) -> Iterator[Processes]:
    processes = Processes(router, tmp_path)
    yield processes
    processes.close()


@pytest.fixture
def client(router: str) -> Iterator[Any]:
    with open_session("client", connect=[router]) as session:
        yield session


def run_status(session: Any, run: str) -> Status | None:
    for reply in session.get(f"evofleet/{run}/status", timeout=2.0):
        if reply.ok is not None:
            return Status.decode(reply.ok.payload.to_bytes())
    return None


def wait_for(predicate: Callable[[], Any], timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def write_run_file(path: Path, world: Path, population: int, budget: int,
                   lease_s: float = 30.0, grace_s: float = 1.0) -> Path:
    path.write_text(f'task = "reaching"\nenv = "{world}"\nseed = 7\n'
                    f"[gp]\npopulation = {population}\nmax_evaluations = {budget}\n"
                    "stagnation_generations = 1000.0\n"
                    f"[dispatch]\nlease_s = {lease_s}\ngrace_s = {grace_s}\n"
                    "checkpoint_s = 0.5\n")
    return path


def read_records(paths: list[Path]) -> list[dict[str, Any]]:
    rows = []
    for path in paths:
        if path.exists():
            rows += [json.loads(line) for line in path.read_text().splitlines() if line]
    return rows


def status_dict(status: Status) -> dict[str, Any]:
    return asdict(status)
