"""``evofleet memo serve`` as a process: acknowledged observations survive kill -9."""

from __future__ import annotations

import signal
from typing import Any

import pytest

from memo_store import Counters, MemoClient, query_stats, wait_for_store

from .conftest import SPACE, StoreProcess

pytestmark = pytest.mark.integration


def _record(client: MemoClient, key: tuple[int, int, int]) -> None:
    client.record(client.new_observation(key, [(float(k), 1.0) for k in (*key, 0)], False,
                                         True, 5.0, "r1", physical=False))


def test_every_acknowledged_observation_survives_kill_9(store_process: StoreProcess,
                                                        session: Any) -> None:
    store_process.start()
    wait_for_store(session, timeout_s=20.0)
    keys = [(i, 59 - i, (7 * i) % 60) for i in range(40)]
    client = MemoClient(session, SPACE, retry_s=0.0)
    for key in keys:
        _record(client, key)
        assert client.pending == 0  # acknowledged, after the store's commit
    client.count(Counters(lookups=40, misses=40, physical_moves=40, robot_time_s=40.0,
                          estimated_time_without_memo_s=40.0))
    assert client.flush() is True

    assert store_process.signal(signal.SIGKILL) == -signal.SIGKILL
    store_process.start()
    wait_for_store(session, timeout_s=20.0)
    found = client.lookup(keys)
    assert all(entry is not None and entry.count == 1 for entry in found)
    assert [entry.key for entry in found if entry is not None] == keys
    stats = query_stats(session)["spaces"][SPACE.name]
    assert (stats["entries"], stats["observations"], stats["lookups"]) == (40, 40, 40)
    client.close()


def test_sigterm_closes_the_store_cleanly(store_process: StoreProcess, session: Any) -> None:
    store_process.start()
    wait_for_store(session, timeout_s=20.0)
    with MemoClient(session, SPACE) as client:
        _record(client, (1, 2, 3))
    assert store_process.signal(signal.SIGTERM) == 0
    log = store_process.log.read_text()
    assert "memo store ready" in log and "memo store stopped" in log
