"""The README's "Try it with the emulator" walkthrough, run as written, and the agent's exit.

The walkthrough's commands come from the README itself (``walkthrough.py``): the emulator at
its default noise, the agent with the README's fast moves, as the only worker of a
20-evaluation run. Each run takes a few minutes of real robot time on the emulated arm, so
the variants are few: the SSC-32 on its own, and the Maestro with two CPU-burning processes
competing for the cores.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from evofleet._cmd_agent import AGENT_EXAMPLE
from schemas import free_endpoint

from .conftest import Processes, wait_for
from .walkthrough import README, Outcome, Walkthrough, readme_commands

MIN_EVALUATIONS = 20


def test_the_agent_help_shows_the_readme_command_and_no_markup() -> None:
    assert AGENT_EXAMPLE in README.read_text()
    for command in ("agent", "emulate"):
        shown = subprocess.run([sys.executable, "-m", "evofleet.cli", command, "--help"],
                               capture_output=True, text=True, timeout=60).stdout
        assert "``" not in shown and "::" not in shown and ":class:" not in shown, shown
        if command == "agent":
            assert AGENT_EXAMPLE.splitlines()[-1].strip() in shown


def check_completed(outcome: Outcome) -> None:
    text = outcome.outputs
    assert outcome.agent_status == 0, text.get("agent", "")[-3000:]
    assert outcome.coordinator_status == 0, text.get("coordinator", "")[-2000:]
    assert outcome.evaluations is not None and outcome.evaluations >= MIN_EVALUATIONS
    agent = text["agent"]
    assert "reprojection error" in agent and "saved to camera.json" in agent
    assert len(re.findall(r"^  evaluation \d+ ", agent, re.M)) >= 1
    assert "the run is over" in agent
    stats = text["stats"]  # `evofleet memo stats`, the walkthrough's last step
    assert re.search(r"space arm3\.lab \(arm3, world A-\w+, calibration arm3\.lab, physical\)",
                     stats), stats
    physical = re.search(r"moves: physical (\d+)", stats)
    assert physical is not None and int(physical.group(1)) > 0


@pytest.mark.integration
@pytest.mark.timeout(900)
def test_the_readme_walkthrough_completes_its_run(tmp_path: Path) -> None:
    assert [line.split()[1] for line in readme_commands()] == [
        "router", "memo", "coordinator", "emulate", "agent", "memo"]
    check_completed(Walkthrough(tmp_path, free_endpoint()).run())
    assert (tmp_path / "camera.json").exists() and (tmp_path / "memo.sqlite").exists()


@pytest.fixture
def two_busy_processes() -> Iterator[None]:
    """Two processes burning a core each, for as long as the test runs."""
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        yield
    finally:
        for burner in burners:
            os.kill(burner.pid, signal.SIGKILL)
            burner.wait(10)


@pytest.mark.integration
@pytest.mark.timeout(1200)
def test_the_walkthrough_on_the_maestro_with_the_cores_busy(
        tmp_path: Path, two_busy_processes: None) -> None:
    commands = readme_commands("maestro")
    assert "evofleet emulate maestro --world A" in commands
    check_completed(Walkthrough(tmp_path, free_endpoint(), device="maestro",
                                agent_timeout_s=900.0).run())


@pytest.mark.integration
def test_an_agent_beside_simulated_workers_exits_soon_after_the_run(
        procs: Processes, client: Any) -> None:
    from memo_store import wait_for_store

    procs.start("memo", "memo", "serve", "--db", str(procs.tmp / "memo.sqlite"))
    wait_for_store(client, timeout_s=30.0)
    coordinator = procs.start("coordinator", "coordinator", "--env", "A", "--run", "beside",
                              "--seed", "11", "--max-evaluations", "300", "--json",
                              "--runs-dir", str(procs.tmp / "runs"))
    emulator = subprocess.Popen([sys.executable, "-m", "evofleet._cmd_emulate", "ssc32",
                                 "--world", "A"], stdout=subprocess.PIPE, text=True)
    try:
        assert emulator.stdout is not None
        printed = dict(emulator.stdout.readline().split() for _ in range(3))
        agent = procs.start("agent", "agent", "--driver", "ssc32", "--port", printed["serial"],
                            "--camera", printed["camera"], "--calibrate-from",
                            printed["calibration"], "--calibration-interval", "0",
                            "--calibration", str(procs.tmp / "camera.json"), "--world", "A",
                            "--run", "beside", "--move-ms", "100", "--reset-ms", "300",
                            "--journal-dir", str(procs.tmp / "journals"), "--json")
        agent_out = procs.tmp / "agent.out"
        wait_for(lambda: "waiting for jobs" in agent_out.read_text() or agent.poll() is not None,
                 90, "the agent to start")
        time.sleep(1.0)  # its first job under way
        procs.start("sim", "worker", "--memo", "--run", "beside", "--journal-dir",
                    str(procs.tmp / "journals"))
        coordinator.wait(120)
        ended = time.monotonic()
        agent.wait(30)
        after = time.monotonic() - ended
    finally:
        os.kill(emulator.pid, signal.SIGTERM)
        emulator.wait(10)
    assert coordinator.returncode == 0
    run = json.loads((procs.tmp / "coordinator.out").read_text().strip().splitlines()[-1])
    assert run["stop_reason"] in ("solved", "budget") and run["evaluations"] > 0
    assert agent.returncode == 0, agent_out.read_text()[-3000:]
    assert after < 5.0, after
    assert "the run is over" in agent_out.read_text()
