"""The worker-side client: cache, events, read-through, journal replayed exactly once."""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from memo_store import Counters, JournalError, MemoClient, MemoError, Observation, query_stats
from schemas import open_session

from .conftest import SPACE, InProcessStore

pytestmark = pytest.mark.integration


def _obs(client: MemoClient, key: tuple[int, int, int], robot: str = "r1") -> Observation:
    points = [(float(key[0]), 0.0), (1.0, 1.0), (2.0, 2.0), (3.0, float(key[2]))]
    return client.new_observation(key, points, hit=False, see=True, distance=10.0,
                                  robot=robot, physical=False)


def _eventually(predicate: Callable[[], Any], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def _wait(predicate: Callable[[], Any], what: str, timeout: float = 5.0) -> None:
    if not _eventually(predicate, timeout):
        raise AssertionError(f"timed out waiting for {what}")


def _space_stats(session: Any) -> dict[str, Any]:
    return dict(query_stats(session)["spaces"][SPACE.name])


def test_a_second_client_knows_at_once_what_the_first_observed(store: InProcessStore,
                                                               router: str) -> None:
    with open_session("client", connect=[router]) as s1, \
            open_session("client", connect=[router]) as s2, \
            MemoClient(s1, SPACE) as first, MemoClient(s2, SPACE) as second:
        # An event put before the second's subscription has reached the router reaches no
        # one: the first records probes until one is announced to the second.
        for probe in range(50):
            first.record(_obs(first, (0, 0, probe)))
            if _eventually(lambda probe=probe: second.peek((0, 0, probe)) is not None,
                           timeout=0.2):
                break
        applied = second.events_applied
        first.record(_obs(first, (4, 5, 6)))
        assert first.pending == 0
        _wait(lambda: second.peek((4, 5, 6)) is not None, "the event")
        assert second.events_applied == applied + 1 and second.store_lookups == 0
        entry = second.get((4, 5, 6))
        assert entry is not None and entry.first_robot == "r1" and entry.points[0] == (4.0, 0.0)


def test_a_local_miss_reads_through_in_one_batch(store: InProcessStore, session: Any) -> None:
    with MemoClient(session, SPACE) as writer:
        for key in [(10, 10, 10), (10, 10, 11), (11, 11, 11)]:
            writer.record(_obs(writer, key))
    with MemoClient(session, SPACE, preload=False) as late:
        assert late.entries == 0  # it saw none of the events
        assert late.get((10, 10, 10)) is not None
        assert late.store_lookups == 1
        # the neighbours came with the same batch: no second query
        assert late.get((10, 10, 11)) is not None and late.get((11, 11, 11)) is not None
        assert late.store_lookups == 1
        assert late.get((30, 30, 30)) is None and late.store_lookups == 2


def test_a_client_preloads_the_space(store: InProcessStore, session: Any) -> None:
    with MemoClient(session, SPACE) as writer:
        for i in range(20):
            writer.record(_obs(writer, (i, 1, 2)))
    with MemoClient(session, SPACE) as reader:
        assert reader.entries == 20
        assert reader.free_grid()[5, 1, 2] and not reader.free_grid()[5, 1, 3]


def test_a_journal_is_replayed_exactly_once(router: str, tmp_path: Path) -> None:
    journal = tmp_path / "worker.journal"
    with open_session("client", connect=[router]) as session:
        # no store yet: everything stays in the journal
        offline = MemoClient(session, SPACE, journal=journal, retry_s=0.0)
        for i in range(3):
            offline.record(_obs(offline, (i, 0, 0)))
        offline.count(Counters(lookups=5, hits=2, misses=3, physical_moves=3,
                               virtual_moves=2, robot_time_s=3.0,
                               estimated_time_without_memo_s=5.0))
        assert offline.flush() is False and offline.pending == 3
        offline.close()  # the worker stops (or dies) before any acknowledgement
        stale = tmp_path / "stale.journal"
        shutil.copy(journal, stale)
        store = InProcessStore(router, tmp_path / "memo.db").start()
        try:
            restarted = MemoClient(session, SPACE, journal=journal)
            assert restarted.pending == 0 and restarted.unreported.is_zero()
            restarted.close()
            # a journal whose acknowledgements never reached the disk is replayed again:
            # the store recognises every observation id and report sequence number
            again = MemoClient(session, SPACE, journal=stale)
            assert again.pending == 0
            again.close()
            stats = _space_stats(session)
            assert stats["observations"] == 3 and stats["entries"] == 3
            assert stats["lookups"] == 5 and stats["misses"] == 3 and stats["robot_time_s"] == 3.0
            assert store.storage is not None
            assert store.storage.lookup(SPACE.name, ((0, 0, 0),))[0].count == 1  # type: ignore[union-attr]
        finally:
            store.stop()


def test_acknowledged_work_leaves_an_empty_journal(store: InProcessStore, session: Any,
                                                   tmp_path: Path) -> None:
    journal = tmp_path / "w.journal"
    with MemoClient(session, SPACE, journal=journal) as client:
        client.record(_obs(client, (1, 1, 1)))
        client.count(Counters(lookups=1, misses=1, physical_moves=1, robot_time_s=1.0))
        assert client.flush() is True
    with MemoClient(session, SPACE, journal=journal) as reopened:
        assert reopened.pending == 0 and reopened.unreported.is_zero()
    assert _space_stats(session)["lookups"] == 1


def test_one_journal_serves_one_client(store: InProcessStore, session: Any,
                                       tmp_path: Path) -> None:
    journal = tmp_path / "w.journal"
    with MemoClient(session, SPACE, journal=journal), \
            pytest.raises(JournalError, match="in use"):
        MemoClient(session, SPACE, journal=journal)
    other = type(SPACE)(name="other.space")
    with pytest.raises(JournalError, match="journal of space"):
        MemoClient(session, other, journal=journal)


def test_a_store_that_lost_its_database_gets_the_space_again(router: str,
                                                             tmp_path: Path) -> None:
    with open_session("client", connect=[router]) as session:
        store = InProcessStore(router, tmp_path / "first.db").start()
        client = MemoClient(session, SPACE, retry_s=0.0)
        client.record(_obs(client, (2, 2, 2)))
        store.stop()
        store = InProcessStore(router, tmp_path / "second.db").start()
        try:
            client.record(_obs(client, (3, 3, 3)))
            assert client.pending == 0
            assert _space_stats(session)["entries"] == 1
        finally:
            client.close()
            store.stop()


def test_observations_of_the_other_kind_are_refused_locally(store: InProcessStore,
                                                            session: Any) -> None:
    with MemoClient(session, SPACE) as client:
        physical = client.new_observation((1, 1, 1), [(0.0, 0.0)] * 4, False, True, 1.0,
                                          "arm", physical=True)
        with pytest.raises(MemoError, match="simulated"):
            client.record(physical)
        assert client.pending == 0 and client.peek((1, 1, 1)) is None


def test_counts_made_while_the_store_is_away_are_reported_once(router: str,
                                                              tmp_path: Path) -> None:
    one = Counters(lookups=3, hits=2, misses=1, physical_moves=1, virtual_moves=2,
                   robot_time_s=1.0, estimated_time_without_memo_s=3.0)
    with open_session("client", connect=[router]) as session:
        client = MemoClient(session, SPACE, journal=tmp_path / "w.journal", retry_s=0.0)
        for _ in range(3):
            client.count(one)
            assert client.flush() is False
        assert client.unreported == one + one + one
        store = InProcessStore(router, tmp_path / "memo.db").start()
        try:
            assert client.flush() is True and client.unreported.is_zero()
            assert client.flush() is True
            stats = _space_stats(session)
            assert (stats["lookups"], stats["hits"], stats["robot_time_s"]) == (9, 6, 3.0)
        finally:
            client.close()
            store.stop()
