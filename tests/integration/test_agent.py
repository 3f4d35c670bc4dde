"""``evofleet agent`` on an emulated controller (pty) and camera (MJPEG), in a fleet on loopback.

Router, memo store, coordinator, emulator, agents and workers are separate processes started by
command line; only they are signalled, by pid.
"""

from __future__ import annotations

import json
import signal
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from memo_store import MemoStorage, query_stats, wait_for_store
from robot_agents import ArmGeometry, MjpegServer, parse_world

from ..robot_agents.test_device_emulators import WORLD_TEXT, EmulatorProcess
from .conftest import Processes, read_records, wait_for, write_run_file

pytestmark = pytest.mark.integration

AGENT_WORLD = WORLD_TEXT + "steps 20\n"
"""The emulator's world with short evaluations: a job takes a few seconds on the emulated arm."""
FAST = ("--move-ms", "100", "--reset-ms", "300", "--calibration-interval", "0")


@pytest.fixture
def world_file(tmp_path: Path) -> Path:
    path = tmp_path / "lab.world"
    path.write_text(AGENT_WORLD)
    return path


@pytest.fixture
def fleet(procs: Processes, client: Any) -> Processes:
    """Router (the procs' own), memo store and nothing else yet."""
    procs.start("memo", "memo", "serve", "--db", str(procs.tmp / "memo.sqlite"))
    wait_for_store(client, timeout_s=30.0)
    return procs


@pytest.fixture
def emulator(world_file: Path) -> Iterator[EmulatorProcess]:
    process = EmulatorProcess("ssc32", world_file, "--seed", "4")
    yield process
    process.close()


def start_coordinator(procs: Processes, world: Path, run: str, budget: int) -> Any:
    run_file = write_run_file(procs.tmp / f"{run}.toml", world, population=4, budget=budget)
    return procs.start("coordinator", "coordinator", "--config", str(run_file), "--run", run,
                       "--runs-dir", str(procs.tmp / "runs"), "--json")


def start_agent(procs: Processes, name: str, world: Path, run: str, port: str, camera: str,
                calibration: Path, *extra: str) -> Any:
    return procs.start(name, "agent", "--driver", "ssc32", "--port", port, "--camera", camera,
                       "--calibration", str(calibration), "--world", str(world), "--run", run,
                       "--journal-dir", str(procs.tmp / "journals"), "--json", *FAST, *extra)


def agent_summary(procs: Processes, name: str) -> dict[str, Any]:
    lines = [line for line in (procs.tmp / f"{name}.out").read_text().splitlines()
             if line.startswith("{")]
    assert lines, (procs.tmp / f"{name}.out").read_text()
    return dict(json.loads(lines[-1]))


def space_stats(client: Any, space: str) -> dict[str, Any] | None:
    stats = query_stats(client, timeout_s=3.0).get("spaces", {})
    return stats.get(space)


def output(procs: Processes, name: str) -> str:
    return (procs.tmp / f"{name}.out").read_text()


def stored_entries(procs: Processes, space: str) -> list[Any]:
    """The space's entries read from the store's database (after the store is stopped)."""
    storage = MemoStorage(procs.tmp / "memo.sqlite")
    try:
        entries, _ = storage.scan(space, -1, 100_000)
        return entries
    finally:
        storage.close()


def test_an_agent_attaches_contributes_and_holds_its_robot(
        fleet: Processes, client: Any, emulator: EmulatorProcess, world_file: Path) -> None:
    start_coordinator(fleet, world_file, "lab", budget=200)
    calibration = fleet.tmp / "camera.json"
    port, camera = emulator.info["serial"], emulator.info["camera"]
    agent = start_agent(fleet, "agent", world_file, "lab", port, camera, calibration,
                        "--calibrate-from", emulator.info["calibration"], "--space", "lab-arm",
                        "--id", "arm-a")
    wait_for(lambda: "driving" in output(fleet, "agent") or agent.poll() is not None, 60,
             "the agent to start")
    assert agent.poll() is None, output(fleet, "agent")
    assert json.loads(calibration.read_text())["views"] >= 6  # saved for the next start

    second = start_agent(fleet, "second", world_file, "lab", port, camera, calibration,
                         "--id", "arm-b")
    assert second.wait(60) == 2
    assert "held by another process" in output(fleet, "second")
    same_name = start_agent(fleet, "same-name", world_file, "lab", "/dev/null", camera,
                            calibration, "--id", "arm-a")
    assert same_name.wait(60) == 2
    assert "agent arm-a already drives its robot" in output(fleet, "same-name")

    stats = wait_for(lambda: (s := space_stats(client, "lab-arm")) and s["lookups"] and s,
                     90, "the agent's first evaluation in the memo")
    assert stats["physical"] is True and stats["physical_moves"] > 0
    fleet.kill(agent, signal.SIGTERM)
    assert agent.returncode == 0, output(fleet, "agent")
    summary = agent_summary(fleet, "agent")
    assert summary["signalled"] and summary["evaluations"] >= 1
    assert summary["stop_attempts"] >= 1
    final = space_stats(client, "lab-arm")
    assert final is not None
    assert final["observations"] == summary["observations_recorded"]
    assert final["physical_moves"] == summary["physical_moves"] > 0
    assert final["entries"] > 0


class FlakyCamera:
    """Re-serves the emulator's camera with every third frame black (a camera glitch)."""

    def __init__(self, upstream: str) -> None:
        self.capture = cv2.VideoCapture(upstream)
        assert self.capture.isOpened()
        self.latest: np.ndarray | None = None
        self.served = 0
        self.closing = threading.Event()
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()
        wait_for(lambda: self.latest is not None, 10, "the upstream camera")
        self.server = MjpegServer({"camera": self.frame}, fps=20).start()

    def _pump(self) -> None:
        while not self.closing.is_set():
            ok, frame = self.capture.read()
            if ok:
                self.latest = frame

    def frame(self) -> np.ndarray:
        self.served += 1
        assert self.latest is not None
        return np.zeros_like(self.latest) if self.served % 3 == 0 else self.latest.copy()

    def close(self) -> None:
        self.server.close()
        self.closing.set()
        self.thread.join(5)
        self.capture.release()


def test_unreadable_frames_are_retried_and_never_reach_the_memo(
        fleet: Processes, client: Any, emulator: EmulatorProcess, world_file: Path) -> None:
    start_coordinator(fleet, world_file, "glitch", budget=200)
    flaky = FlakyCamera(emulator.info["camera"])
    try:
        agent = start_agent(fleet, "agent", world_file, "glitch", emulator.info["serial"],
                            flaky.server.url("camera"), fleet.tmp / "camera.json",
                            "--calibrate-from", emulator.info["calibration"],
                            "--space", "glitchy")
        # every third frame is black: over a score of frames read some must have been
        wait_for(lambda: (s := space_stats(client, "glitchy")) and s["physical_moves"] >= 20,
                 150, "twenty physical moves of the agent in the memo")
        fleet.kill(agent, signal.SIGTERM)
    finally:
        flaky.close()
    summary = agent_summary(fleet, "agent")
    assert summary["invalid_frames"] > 0 and summary["evaluations"] >= 1
    final = space_stats(client, "glitchy")
    assert final is not None and final["observations"] == summary["observations_recorded"]
    fleet.kill(fleet.started[0], signal.SIGTERM)  # the memo store, to read its database
    ideal = ArmGeometry(parse_world(AGENT_WORLD))
    entries = stored_entries(fleet, "glitchy")
    assert entries
    for entry in entries:  # a black frame would have given no arm at all, never one elsewhere
        expected = ideal.points(entry.key)
        errors = np.hypot(*(np.array(entry.points) - np.array(expected)).T)
        assert errors.max() < 12.0, (entry.key, entry.points)


def commanded(emulator: EmulatorProcess) -> list[int]:
    url = emulator.info["camera"].replace("camera.mjpg", "truth.json")
    with urllib.request.urlopen(url, timeout=5) as reply:
        return list(json.loads(reply.read())["config"])


def moving_mid_job(client: Any, emulator: EmulatorProcess, space: str) -> bool:
    """True once the arm has started three motions within one job: a hit moves the arm back,
    so by then at least one observation of the running job is complete (and only staged)."""
    stats = space_stats(client, space)
    ended = stats["lookups"] if stats else 0
    changes, last = 0, commanded(emulator)
    deadline = time.monotonic() + 10.0
    while changes < 3 and time.monotonic() < deadline:
        time.sleep(0.02)
        now = commanded(emulator)
        changes, last = changes + (now != last), now
    stats = space_stats(client, space)
    return changes >= 3 and (stats["lookups"] if stats else 0) == ended


def test_a_port_vanishing_mid_job_hands_the_job_to_another_worker(
        fleet: Processes, client: Any, emulator: EmulatorProcess, world_file: Path) -> None:
    coordinator = start_coordinator(fleet, world_file, "unplug", budget=40)
    agent = start_agent(fleet, "agent", world_file, "unplug", emulator.info["serial"],
                        emulator.info["camera"], fleet.tmp / "camera.json",
                        "--calibrate-from", emulator.info["calibration"], "--space", "unplug",
                        "--id", "arm-u")
    wait_for(lambda: (s := space_stats(client, "unplug")) and s["lookups"], 120,
             "the agent's first evaluation in the memo")
    wait_for(lambda: moving_mid_job(client, emulator, "unplug"), 90,
             "a job that has moved the arm")
    fleet.kill(emulator.proc)  # type: ignore[arg-type]
    assert agent.wait(60) == 1, output(fleet, "agent")
    text = output(fleet, "agent")
    assert "failed during job" in text and "servos told to stop" in text
    summary = agent_summary(fleet, "agent")
    assert summary["discarded_evaluations"] == 1 and summary["discarded_observations"] > 0
    failed_job = summary["failed"].split("failed during job ", 1)[1].split(" ", 1)[0]

    record = fleet.tmp / "sim.jsonl"
    fleet.start("sim", "worker", "--run", "unplug", "--id", "sim-1", "--memo", "--journal-dir",
                str(fleet.tmp / "journals"), "--record", str(record))
    coordinator.wait(120)
    assert coordinator.returncode == 0, output(fleet, "coordinator")
    run = json.loads(output(fleet, "coordinator").strip().splitlines()[-1])
    assert run["evaluations"] == 40 and run["requeued"] >= 1
    redone = [r for r in read_records([record]) if r["job_id"] == failed_job]
    assert [r["ack"] for r in redone] == ["accepted"]
    stats = space_stats(client, "unplug")
    assert stats is not None
    # what the store holds is exactly what the finished evaluations observed
    assert stats["observations"] == summary["observations_recorded"]
    assert stats["lookups"] == summary["lookups"]
