"""`evofleet up`: router and coordinator in the launcher, workers as children, no fixed linger."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from coordinator import read_checkpoint
from evofleet._children import Children
from evofleet._processfleet import UNREACHABLE_WORLD
from evofleet._up import _router_session
from schemas import free_endpoint, open_session

pytestmark = pytest.mark.integration

# Far longer than any test waits: a fleet that ends at all has ended because every worker
# was told the run is over, not because this ran out.
NEVER_S = 3000.0


def _run_file(tmp: Path, budget: int) -> Path:
    (tmp / "far.world").write_text(UNREACHABLE_WORLD.format(steps=200))
    run_file = tmp / "run.toml"
    run_file.write_text(f'task = "reaching"\nenv = "{tmp / "far.world"}"\nseed = 5\n'
                        f"[gp]\npopulation = 30\nmax_evaluations = {budget}\n"
                        "stagnation_generations = 1000.0\n"
                        f"[dispatch]\nlinger_s = {NEVER_S}\n")
    return run_file


def _up(tmp: Path, run: str, *extra: str) -> tuple[dict[str, Any], str]:
    done = subprocess.run(
        [sys.executable, "-m", "evofleet.cli", "up", "--config", str(_run_file(tmp, 240)),
         "--run", run, "--runs-dir", str(tmp / "runs"), "--listen", "auto", "--workers", "2",
         "--batch", "4", "--json", "--quiet", *extra],
        capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


def test_the_fleet_ends_once_every_worker_is_told_and_loses_no_result(tmp_path: Path) -> None:
    summary, stderr = _up(tmp_path, "told")
    assert summary["stop_reason"] == "budget" and summary["evaluations"] == 240
    run_dir = tmp_path / "runs" / "told"
    state = read_checkpoint(run_dir)
    assert len(state["ledger"]["completed"]) == state["strategy"]["evaluations"] == 240
    # Every result a worker computed was handed in and settled: inserted, or counted late
    # (evaluated while the run was being decided) or as a duplicate. The simulated fleet
    # evaluates a program once: copies are told the outcome it had (reused).
    evaluated = [int(n) for n in re.findall(r"worker \S+: (\d+) evaluations", stderr)]
    assert len(evaluated) == 2 and summary["reused"] > 0
    assert sum(evaluated) + summary["reused"] == (summary["evaluations"] + summary["late"]
                                                  + summary["duplicates"])
    assert (run_dir / "fitness_curve.png").stat().st_size > 1000
    assert json.loads((run_dir / "summary.json").read_text())["evaluations"] == 240


def test_no_plot_leaves_the_curve_as_csv_only(tmp_path: Path) -> None:
    summary, _ = _up(tmp_path, "no-plot", "--no-plot")
    run_dir = tmp_path / "runs" / "no-plot"
    assert not (run_dir / "fitness_curve.png").exists()
    rows = (run_dir / "fitness_curve.csv").read_text().splitlines()
    assert rows[0] == "evaluations,generations,best_fitness" and len(rows) > 1
    assert summary["evaluations"] == 240


def test_the_launchers_router_session_serves_clients_that_connect_to_it() -> None:
    endpoint = free_endpoint()
    with _router_session(endpoint) as router:
        queryable = router.declare_queryable("evofleet/test/echo",
                                             lambda query: query.reply(query.key_expr, b"here"))
        with open_session("client", connect=[endpoint]) as client:
            replies = list(client.get("evofleet/test/echo", timeout=5.0))
        queryable.undeclare()
    assert [r.ok.payload.to_bytes() for r in replies if r.ok is not None] == [b"here"]


def test_a_bad_run_file_ends_the_launch_and_the_children_spawned_before_it(
        tmp_path: Path) -> None:
    # The workers are spawned before the run file is read; a launch that fails there must
    # still end them (a non-daemon child left waiting would keep the launcher alive), say
    # what is wrong and make no run directory.
    run_file = tmp_path / "run.toml"
    run_file.write_text('task = "reaching"\n[gp]\npopulation = "many"\n')
    done = subprocess.run(
        [sys.executable, "-m", "evofleet.cli", "up", "--config", str(run_file), "--runs-dir",
         str(tmp_path / "runs"), "--listen", "auto", "--workers", "2", "--quiet"],
        capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr[-3000:]
    assert "population" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "runs").exists()


def test_a_child_that_dies_while_importing_is_reported_not_raised(tmp_path: Path) -> None:
    fleet = Children()
    try:
        fleet.spawn("worker-0", ("evofleet_no_such_module",))
        assert fleet.processes["worker-0"].wait(60) != 0
        fleet.start("worker-0", ["worker", "--robot", "sim", "--connect", free_endpoint()])
        assert fleet.workers_failed()
    finally:
        fleet.stop()
