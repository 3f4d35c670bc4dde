"""The README's "Try it with the emulator" walkthrough, run as it is written.

The commands are read from the README's code block (continuations joined, comments dropped),
each started as the shell would, with the ``evofleet`` of this interpreter's environment, in a
directory of their own. What the README leaves to the reader is done the reader's way: the
commands that end in ``&`` run in the background, the emulator's printed addresses replace the
example ones in the agent's command, and the agent is waited for. ``EVOFLEET_ENDPOINT`` moves
the whole walkthrough to a free port (the README's router takes the default one otherwise).

The benchmark ``benchmarks/agent_walkthrough.py`` runs it too, with options added to some
commands (the emulator's noise and seed, the agent's ``--json``); the tests run it unchanged.
Only this walkthrough's own processes are ever signalled, by pid.
"""

from __future__ import annotations

import os
import queue
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from evofleet._processfleet import wait_for_port

README = Path(__file__).resolve().parents[2] / "README.md"
SECTION = "### Try it with the emulator"
EXAMPLE_ADDRESSES = {"serial": "/dev/pts/7", "camera": "http://127.0.0.1:40123/camera.mjpg",
                     "calibration": "http://127.0.0.1:40123/calibration.mjpg"}
"""The addresses the README shows, replaced by those the emulator prints."""


def readme_commands(device: str = "ssc32") -> list[str]:
    """The walkthrough's command lines, as the README writes them (for ``device``: the README
    says ``emulate maestro`` and ``--driver maestro`` do the same with the Maestro)."""
    text = README.read_text()
    block = text.split(SECTION, 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]
    lines = []
    for line in block.replace("\\\n", " ").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            lines.append(re.sub(r"\s+", " ", line))
    if device != "ssc32":
        lines = [line.replace("emulate ssc32", f"emulate {device}")
                 .replace("--driver ssc32", f"--driver {device}") for line in lines]
    return lines


@dataclass
class Outcome:
    """What one walkthrough did."""

    agent_status: int | None
    """The agent's exit status (None: it did not end in time and was killed)."""
    agent_s: float
    """From the agent's start to its end, s."""
    coordinator_status: int | None
    """The coordinator's exit status (None: still running when the agent ended, killed)."""
    after_run_s: float | None
    """From the coordinator's end (the run's) to the agent's, s."""
    outputs: dict[str, str] = field(default_factory=dict)
    """Each command's stdout and stderr, by name (router, memo, coordinator, emulate, agent,
    stats)."""

    @property
    def evaluations(self) -> int | None:
        """Evaluations the coordinator's summary counts."""
        found = re.search(r"after (\d+) evaluations", self.outputs.get("coordinator", ""))
        return int(found.group(1)) if found else None


class Walkthrough:
    """Runs the README's commands in ``workdir``, on the router at ``endpoint``."""

    def __init__(self, workdir: Path, endpoint: str, *, device: str = "ssc32",
                 extra: Mapping[str, Sequence[str]] | None = None,
                 agent_timeout_s: float = 600.0) -> None:
        self.workdir = workdir
        self.endpoint = endpoint
        self.commands = readme_commands(device)
        self.extra = dict(extra or {})
        """Options added to a command, by its name (emulate, agent, ...)."""
        self.agent_timeout_s = agent_timeout_s
        self.env = {**os.environ, "EVOFLEET_ENDPOINT": endpoint, "PYTHONUNBUFFERED": "1"}
        self.evofleet = str(Path(sys.executable).with_name("evofleet"))
        self.started: dict[str, subprocess.Popen[bytes]] = {}

    def run(self) -> Outcome:
        try:
            return self._run()
        finally:
            self.close()

    def _run(self) -> Outcome:
        addresses: dict[str, str] = {}
        agent_start = agent_end = coordinator_end = 0.0
        agent_status: int | None = None
        for line in self.commands:
            argv = shlex.split(line.removesuffix("&"))
            name = argv[1]
            if name == "memo" and argv[2] == "stats":
                self._once("stats", argv)
            elif name == "emulate":
                addresses = self._emulator(argv)
            elif name == "agent":
                argv = [addresses.get(a, a) for a in argv]
                agent_start = time.monotonic()
                agent = self._start("agent", argv)
                agent_status, coordinator_end = self._wait_agent(agent)
                agent_end = time.monotonic()
            else:
                self._start(name, argv)
                if name == "router":
                    self._wait_for_router()
        coordinator = self.started.get("coordinator")
        coordinator_status = coordinator.poll() if coordinator is not None else None
        if coordinator_status is not None and not coordinator_end:
            coordinator_end = agent_end  # it ended as the agent did
        if coordinator_status is None and coordinator is not None:
            try:  # the run is over by now; its summary follows at once
                coordinator_status = coordinator.wait(15)
                coordinator_end = coordinator_end or time.monotonic()
            except subprocess.TimeoutExpired:
                pass
        after = agent_end - coordinator_end if coordinator_end else None
        return Outcome(agent_status=agent_status, agent_s=agent_end - agent_start,
                       coordinator_status=coordinator_status, after_run_s=after,
                       outputs=self.outputs())

    def _argv(self, name: str, argv: list[str]) -> list[str]:
        return [self.evofleet, *argv[1:], *self.extra.get(name, ())]

    def _start(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        out = open(self.workdir / f"{name}.out", "wb")  # noqa: SIM115 - closed with the process
        process = subprocess.Popen(self._argv(name, argv), cwd=self.workdir, env=self.env,
                                   stdout=out, stderr=subprocess.STDOUT)
        out.close()
        self.started[name] = process
        return process

    def _once(self, name: str, argv: list[str]) -> None:
        done = subprocess.run(self._argv(name, argv), cwd=self.workdir, env=self.env,
                              capture_output=True, timeout=60)
        (self.workdir / f"{name}.out").write_bytes(done.stdout + done.stderr)

    def _wait_for_router(self) -> None:
        wait_for_port(self.endpoint, timeout=30.0)

    def _emulator(self, argv: list[str]) -> dict[str, str]:
        """Start the emulator and read the addresses it prints, up to ``ready``."""
        process = subprocess.Popen(self._argv("emulate", argv), cwd=self.workdir, env=self.env,
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        self.started["emulate"] = process
        lines: queue.Queue[bytes] = queue.Queue()
        threading.Thread(target=_pump, args=(process.stdout, lines, self.workdir /
                                             "emulate.out"), daemon=True).start()
        printed: dict[str, str] = {}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=max(0.01, deadline - time.monotonic())).decode()
            except queue.Empty:
                break
            if line.strip() == "ready":
                return {EXAMPLE_ADDRESSES[k]: v for k, v in printed.items()}
            key, _, value = line.strip().partition(" ")
            if key in EXAMPLE_ADDRESSES:
                printed[key] = value
        raise RuntimeError(f"the emulator printed no addresses: {self.outputs()['emulate']}")

    def _wait_agent(self, agent: subprocess.Popen[bytes]) -> tuple[int | None, float]:
        """The agent's exit status (None if killed at the timeout), and when the
        coordinator ended (0 if it had not)."""
        coordinator = self.started.get("coordinator")
        coordinator_end = 0.0
        deadline = time.monotonic() + self.agent_timeout_s
        while agent.poll() is None and time.monotonic() < deadline:
            if coordinator is not None and not coordinator_end and coordinator.poll() is not None:
                coordinator_end = time.monotonic()
            time.sleep(0.05)
        if agent.poll() is None:
            os.kill(agent.pid, signal.SIGKILL)
            agent.wait(10)
            return None, coordinator_end
        if coordinator is not None and not coordinator_end and coordinator.poll() is not None:
            coordinator_end = time.monotonic()
        return agent.returncode, coordinator_end

    def outputs(self) -> dict[str, str]:
        return {path.stem: path.read_text(errors="replace")
                for path in self.workdir.glob("*.out")}

    def close(self) -> None:
        """End every process still running (SIGTERM, then SIGKILL), by pid."""
        for process in reversed(list(self.started.values())):
            if process.poll() is None:
                os.kill(process.pid, signal.SIGTERM)
        for process in self.started.values():
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                os.kill(process.pid, signal.SIGKILL)
                process.wait(10)


def _pump(stream: IO[bytes] | None, lines: queue.Queue[bytes], copy: Path) -> None:
    assert stream is not None
    with open(copy, "wb") as out:
        for line in stream:
            out.write(line)
            out.flush()
            lines.put(line)
