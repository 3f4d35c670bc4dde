"""A fleet of ``evofleet`` processes on loopback that can be faulted: for tests and benchmarks.

Every component runs as its own OS process (router included), started by command line exactly as
a user would, so kill -9, SIGSTOP and restarts hit real processes. Only processes started here
are ever signalled, by their pid.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from schemas import Status, free_endpoint, open_session

__all__ = ["UNREACHABLE_WORLD", "ProcessFleet", "wait_for_port"]

UNREACHABLE_WORLD = """\
format 1
image 320 240
base 160 228
target 40 40 5
start 30 30 30
steps {steps}
obstacle 60 60 100 100
"""
"""The target is out of the arm's reach, so a run ends by its evaluation budget, never early."""


class ProcessFleet:
    """Router, coordinator and workers (and optionally a memo store) as separate processes."""

    def __init__(self, workdir: Path, budget: int = 400, steps: int = 3000,
                 lease_s: float = 30.0, population: int = 40, run: str = "faulty") -> None:
        self.workdir = workdir
        self.endpoint = free_endpoint()
        self.run = run
        self.run_dir = workdir / "runs" / run
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.records: list[Path] = []
        (workdir / "env.world").write_text(UNREACHABLE_WORLD.format(steps=steps))
        self.run_file = workdir / "run.toml"
        self.run_file.write_text(
            f'task = "reaching"\nenv = "{workdir / "env.world"}"\nseed = 11\n'
            f"[gp]\npopulation = {population}\nmax_evaluations = {budget}\n"
            "stagnation_generations = 1000.0\n"
            f"[dispatch]\nlease_s = {lease_s}\ngrace_s = 1.0\ncheckpoint_s = 0.5\n")

    # ------------------------------------------------------------ starting
    def start(self, name: str, *argv: str, connect: bool = True) -> subprocess.Popen[bytes]:
        extra = ["--connect", self.endpoint] if connect else []
        with open(self.workdir / f"{name}.out", "ab") as out:
            self.procs[name] = subprocess.Popen(
                [sys.executable, "-m", "evofleet.cli", *argv, *extra,
                 "--log-file", str(self.workdir / f"{name}.log")],
                stdout=out, stderr=subprocess.STDOUT,
                env={**os.environ, "PYTHONUNBUFFERED": "1"})
        return self.procs[name]

    def start_router(self) -> None:
        self.start("router", "router", "--listen", self.endpoint, connect=False)
        wait_for_port(self.endpoint)

    def start_coordinator(self, resume: bool = False) -> None:
        if resume:
            self.start("coordinator", "coordinator", "--resume", str(self.run_dir), "--json")
        else:
            self.start("coordinator", "coordinator", "--config", str(self.run_file), "--run",
                       self.run, "--runs-dir", str(self.workdir / "runs"), "--json")

    def start_memo(self) -> None:
        """A memo store on ``<workdir>/memo.sqlite``; returns once it answers."""
        from memo_store import wait_for_store

        self.start("memo", "memo", "serve", "--db", str(self.workdir / "memo.sqlite"))
        with open_session("client", connect=[self.endpoint]) as session:
            wait_for_store(session, timeout_s=20.0)

    def memo_stats(self) -> dict[str, Any]:
        from memo_store import query_stats

        with open_session("client", connect=[self.endpoint]) as session:
            return query_stats(session)

    def memo_worker_args(self, name: str) -> tuple[str, ...]:
        return ("--memo", "--journal-dir", str(self.workdir / "journals" / name))

    def start_worker(self, name: str, *extra: str) -> None:
        record = self.workdir / f"{name}.jsonl"
        if record not in self.records:
            self.records.append(record)
        self.start(name, "worker", "--run", self.run, "--id", name, "--batch", "4",
                   "--record", str(record), *extra)

    def start_all(self, workers: int = 2) -> None:
        self.start_router()
        self.start_coordinator()
        for index in range(workers):
            self.start_worker(f"w{index}")

    # ------------------------------------------------------------ faults and waiting
    def signal(self, name: str, sig: int) -> None:
        os.kill(self.procs[name].pid, sig)
        if sig == signal.SIGKILL:
            self.procs[name].wait(10)

    def stop_while_holding_leases(self, worker: str, attempts: int = 50) -> None:
        """SIGSTOP ``worker`` (the only one running) at a moment it holds leases."""
        for _ in range(attempts):
            self.signal(worker, signal.SIGSTOP)
            time.sleep(0.3)  # a result batch sent just before the stop is settled by now
            status = self.status()
            if status is not None and status.leased > 0:
                return
            self.signal(worker, signal.SIGCONT)
            time.sleep(0.05)
        raise TimeoutError(f"{worker} never held a lease when stopped")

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
        raise TimeoutError(f"fewer than {count} evaluations after {timeout} s")

    def summary(self, timeout: float = 180.0) -> dict[str, Any]:
        coordinator = self.procs["coordinator"]
        coordinator.wait(timeout)
        output = (self.workdir / "coordinator.out").read_text()
        if coordinator.returncode != 0:
            raise RuntimeError(f"coordinator exited {coordinator.returncode}: {output[-2000:]}")
        return json.loads(output.strip().splitlines()[-1])

    def ledger_counts(self, summary: dict[str, Any]) -> dict[str, int]:
        """The coordinator's ledger against the workers' records of acknowledged results."""
        from coordinator import read_checkpoint

        state = read_checkpoint(self.run_dir)
        completed = set(state["ledger"]["completed"])
        rows = [json.loads(line) for path in self.records if path.exists()
                for line in _whole_lines(path)]
        accepted = [row["job_id"] for row in rows if row["ack"] == "accepted"]
        return {"evaluations": int(summary["evaluations"]),
                "strategy_evaluations": int(state["strategy"]["evaluations"]),
                "completed": len(completed),
                "inserted_twice": len(accepted) - len(set(accepted)),
                "lost": len(set(accepted) - completed)}

    def close(self) -> None:
        for process in self.procs.values():
            if process.poll() is None:
                os.kill(process.pid, signal.SIGCONT)
                os.kill(process.pid, signal.SIGKILL)
                process.wait(10)


def _whole_lines(path: Path, timeout: float = 5.0) -> list[str]:
    """The lines of a record file, once it does not end in the middle of one: a worker that
    is still running (one stopped and continued, handing in late) may be appending."""
    deadline = time.monotonic() + timeout
    text = path.read_text()
    while text and not text.endswith("\n") and time.monotonic() < deadline:
        time.sleep(0.05)
        text = path.read_text()
    return [line for line in text.splitlines() if line]


def wait_for_port(endpoint: str, timeout: float = 10.0) -> None:
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"nothing listening on {endpoint} after {timeout} s")
