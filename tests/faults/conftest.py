"""A whole fleet as processes (router included) so that any part of it can be killed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from coordinator import read_checkpoint
from schemas import Status, free_endpoint, open_session

WORLD = """\
format 1
image 320 240
base 160 228
target 40 40 5
start 30 30 30
steps {steps}
obstacle 60 60 100 100
"""
"""The target is out of reach, so a run ends by its evaluation budget, never early."""


class Fleet:
    """Router, coordinator and workers as separate processes; faults hit them by pid."""

    def __init__(self, tmp: Path, budget: int = 400, steps: int = 3000,
                 lease_s: float = 30.0) -> None:
        self.tmp = tmp
        self.endpoint = free_endpoint()
        self.run = "faulty"
        self.run_dir = tmp / "runs" / self.run
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        (tmp / "env.world").write_text(WORLD.format(steps=steps))
        self.run_file = tmp / "run.toml"
        self.run_file.write_text(
            f'task = "reaching"\nenv = "{tmp / "env.world"}"\nseed = 11\n'
            f"[gp]\npopulation = 40\nmax_evaluations = {budget}\n"
            "stagnation_generations = 1000.0\n"
            f"[dispatch]\nlease_s = {lease_s}\ngrace_s = 1.0\ncheckpoint_s = 0.5\n")
        self.records: list[Path] = []

    def start(self, name: str, *argv: str, connect: bool = True) -> subprocess.Popen[bytes]:
        extra = ["--connect", self.endpoint] if connect else []
        out = open(self.tmp / f"{name}.out", "ab")  # noqa: SIM115 - lives with the process
        self.procs[name] = subprocess.Popen(
            [sys.executable, "-m", "evofleet.cli", *argv, *extra,
             "--log-file", str(self.tmp / f"{name}.log")],
            stdout=out, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        return self.procs[name]

    def start_router(self) -> None:
        self.start("router", "router", "--listen", self.endpoint, connect=False)
        _wait_port(self.endpoint)

    def start_coordinator(self, resume: bool = False) -> None:
        if resume:
            self.start("coordinator", "coordinator", "--resume", str(self.run_dir), "--json")
        else:
            self.start("coordinator", "coordinator", "--config", str(self.run_file), "--run",
                       self.run, "--runs-dir", str(self.tmp / "runs"), "--json")

    def start_worker(self, name: str) -> None:
        record = self.tmp / f"{name}.jsonl"
        if record not in self.records:
            self.records.append(record)
        self.start(name, "worker", "--run", self.run, "--id", name, "--batch", "4",
                   "--record", str(record))

    def signal(self, name: str, sig: int) -> None:
        os.kill(self.procs[name].pid, sig)
        if sig == signal.SIGKILL:
            self.procs[name].wait(10)

    def status(self) -> Status | None:
        with open_session("client", connect=[self.endpoint]) as session:
            for reply in session.get(f"evofleet/{self.run}/status", timeout=2.0):
                if reply.ok is not None:
                    return Status.decode(reply.ok.payload.to_bytes())
        return None

    def wait_evaluations(self, count: int, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            status = self.status()
            if status is not None and status.evaluations >= count:
                return
            time.sleep(0.2)
        raise AssertionError(f"fewer than {count} evaluations after {timeout} s")

    def summary(self, timeout: float = 180.0) -> dict[str, Any]:
        coordinator = self.procs["coordinator"]
        coordinator.wait(timeout)
        output = (self.tmp / "coordinator.out").read_text()
        assert coordinator.returncode == 0, output
        return json.loads(output.strip().splitlines()[-1])

    def check_ledger(self, summary: dict[str, Any]) -> dict[str, int]:
        """Coordinator's ledger against the workers' records; returns the counts."""
        state = read_checkpoint(self.run_dir)
        completed = set(state["ledger"]["completed"])
        rows = [json.loads(line) for path in self.records if path.exists()
                for line in path.read_text().splitlines() if line]
        accepted = [row["job_id"] for row in rows if row["ack"] == "accepted"]
        counts = {"evaluations": summary["evaluations"], "completed": len(completed),
                  "inserted_twice": len(accepted) - len(set(accepted)),
                  "lost": len(set(accepted) - completed)}
        assert state["strategy"]["evaluations"] == len(completed) == summary["evaluations"]
        assert counts["inserted_twice"] == 0 and counts["lost"] == 0, counts
        return counts

    def close(self) -> None:
        for process in self.procs.values():
            if process.poll() is None:
                os.kill(process.pid, signal.SIGCONT)
                os.kill(process.pid, signal.SIGKILL)
                process.wait(10)


def _wait_port(endpoint: str, timeout: float = 10.0) -> None:
    import socket

    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"router not listening on {endpoint}")


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[Fleet]:
    instance = Fleet(tmp_path)
    yield instance
    instance.close()
