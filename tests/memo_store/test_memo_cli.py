"""``evofleet memo stats`` and the command registration."""

from __future__ import annotations

import argparse
import json
from typing import Any

import pytest

from evofleet import _cmd_memo
from memo_store import Counters, MemoClient, query_stats

from .conftest import SPACE, InProcessStore


def test_register_adds_serve_and_stats() -> None:
    parser = argparse.ArgumentParser(prog="evofleet")
    _cmd_memo.register(parser.add_subparsers(dest="command"))
    serve = parser.parse_args(["memo", "serve", "--db", "m.db", "--connect", "tcp/h:1",
                               "--connect", "tcp/h:2", "--prefix", "lab"])
    assert serve.func is _cmd_memo.serve and serve.connect == ["tcp/h:1", "tcp/h:2"]
    assert serve.prefix == "lab" and serve.db == "m.db"
    stats = parser.parse_args(["memo", "stats", "--space", SPACE.name, "--json"])
    assert stats.func is _cmd_memo.stats and stats.json and stats.connect is None
    with pytest.raises(SystemExit):
        parser.parse_args(["memo", "serve"])  # --db is required


@pytest.mark.integration
def test_stats_prints_what_query_stats_returns(store: InProcessStore, session: Any,
                                               router: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    with MemoClient(session, SPACE) as client:
        client.record(client.new_observation((1, 1, 1), [(0.0, 0.0)] * 4, False, True, 3.0,
                                             "r1", physical=False))
        client.count(Counters(lookups=4, hits=3, misses=1, physical_moves=1, virtual_moves=3,
                              robot_time_s=1.0, estimated_time_without_memo_s=4.0,
                              compute_s=1.0))
    assert _cmd_memo.main(["stats", "--json", "--connect", router]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == query_stats(session)
    space = printed["spaces"][SPACE.name]
    assert (space["recall"], space["speedup"], space["entries"]) == (0.75, 2.0, 1)
    assert _cmd_memo.main(["stats", "--space", SPACE.name, "--connect", router]) == 0
    text = capsys.readouterr().out
    assert f"space {SPACE.name}" in text and "recall 75.000 %" in text and "2.00x" in text


@pytest.mark.integration
def test_stats_without_a_store_fails_with_a_hint(router: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    assert _cmd_memo.main(["stats", "--connect", router, "--timeout", "0.5"]) == 1
    assert "evofleet memo serve" in capsys.readouterr().err
