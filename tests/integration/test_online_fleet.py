"""`evofleet up --online`: a whole fleet through the memo store, and the statistics it leaves.

The fleet runs to its end; its memo database is then served again by `evofleet memo serve`
and read with `evofleet memo stats --json`, so both the summary's ``memo`` object and the CLI's
answer are checked, deterministically, against each other and against how they must add up.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from .conftest import Processes, wait_for

pytestmark = pytest.mark.integration

FIELDS = ("lookups", "hits", "misses", "recall", "entries", "capacity", "memory_used",
          "physical_moves", "virtual_moves", "sync_moves", "robot_time_s",
          "estimated_time_without_memo_s", "speedup", "disagreements")
MOVE_S = 0.5


def _cli(*argv: str, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "evofleet.cli", *argv], capture_output=True,
                          text=True, timeout=timeout)


def _check_adds_up(memo: dict[str, Any]) -> None:
    assert all(field in memo for field in FIELDS), sorted(set(FIELDS) - set(memo))
    assert memo["lookups"] > 0 and memo["hits"] + memo["misses"] == memo["lookups"]
    assert memo["recall"] == pytest.approx(memo["hits"] / memo["lookups"])
    assert memo["capacity"] == 60 ** 3 and 0 < memo["entries"] <= memo["capacity"]
    assert memo["memory_used"] == pytest.approx(memo["entries"] / memo["capacity"])
    assert memo["virtual_moves"] == memo["hits"]
    # every miss is one physical observation; races between workers may observe a key twice
    assert memo["physical_moves"] == memo["misses"] >= memo["entries"]
    assert memo["observations"] == memo["physical_moves"] + memo["sync_moves"]
    moves = memo["physical_moves"] + memo["sync_moves"]
    assert memo["robot_time_s"] == pytest.approx(moves * MOVE_S)
    assert memo["estimated_time_without_memo_s"] == pytest.approx(memo["lookups"] * MOVE_S)
    assert memo["speedup"] == pytest.approx(memo["estimated_time_without_memo_s"]
                                            / (memo["robot_time_s"] + memo["compute_s"]))
    assert memo["disagreements"] == 0  # the ideal arm sees every configuration alike


@pytest.fixture(scope="module")
def online_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    runs = tmp_path_factory.mktemp("runs")
    done = _cli("up", "--task", "reaching", "--env", "A", "--seed", "3", "--online",
                "--listen", "auto", "--population", "30", "--workers", "2",
                "--max-evaluations", "120", "--move-s", str(MOVE_S), "--run", "online-a",
                "--runs-dir", str(runs),
                "--json", "--quiet", timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    return summary, runs / "online-a"


def test_the_summary_memo_statistics_add_up(online_run: tuple[dict[str, Any], Path]) -> None:
    summary, run_dir = online_run
    assert summary["evaluations"] > 0  # solved or not: the interleaving of two workers decides
    memo = summary["memo"]
    _check_adds_up(memo)
    [space] = memo["spaces"].values()
    assert {key: space[key] for key in FIELDS} == {key: memo[key] for key in FIELDS}
    assert json.loads((run_dir / "summary.json").read_text())["memo"] == memo


def test_memo_stats_reads_the_same_from_the_fleet_store(
        online_run: tuple[dict[str, Any], Path], procs: Processes) -> None:
    summary, run_dir = online_run
    procs.start("memo", "memo", "serve", "--db", str(run_dir / "memo.sqlite"))

    def stats() -> dict[str, Any] | None:
        done = _cli("memo", "stats", "--json", "--connect", procs.endpoint, "--timeout", "2",
                    timeout=30)
        return json.loads(done.stdout) if done.returncode == 0 else None

    body = wait_for(stats, 30, "evofleet memo stats to answer")
    _check_adds_up(body["totals"])
    assert body["totals"]["spaces"] == 1
    # the summary's memo object is the totals, with "spaces" holding the per-space maps
    totals = {key: value for key, value in body["totals"].items() if key != "spaces"}
    assert totals == {key: value for key, value in summary["memo"].items() if key != "spaces"}
    assert body["spaces"] == summary["memo"]["spaces"]


def test_memo_per_worker_gives_each_worker_its_own_space(tmp_path: Path) -> None:
    done = _cli("up", "--task", "reaching", "--env", "A", "--seed", "2", "--online",
                "--listen", "auto", "--population", "20", "--workers", "2",
                "--memo-per-worker", "--memo-entry", "line", "--move-s", str(MOVE_S),
                "--run", "own-a",
                "--runs-dir", str(tmp_path), "--json", "--quiet", timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    memo = json.loads(done.stdout.strip().splitlines()[-1])["memo"]
    assert sorted(memo["spaces"]) == ["own-a-w0", "own-a-w1"]
    for space in memo["spaces"].values():
        _check_adds_up(space)
    assert memo["entries"] == sum(s["entries"] for s in memo["spaces"].values())
    assert memo["lookups"] == sum(s["lookups"] for s in memo["spaces"].values())
