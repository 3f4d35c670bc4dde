"""Look-ups over zenoh in both memo protocol versions, and the client's columnar cache."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from memo_store import (
    Entries,
    EntryColumns,
    Lookup,
    MemoClient,
    MemoRequestError,
    MemoService,
    MemoStorage,
    Scan,
    request,
)
from schemas import Keys, open_session, pack

from .conftest import SPACE, InProcessStore

pytestmark = pytest.mark.integration
KEYS = Keys()
POINTS = [(160.0, 228.0), (160.0, 158.0), (160.0, 103.0), (160.0, 63.0)]


def _fill(session: Any, keys: list[tuple[int, int, int]], hit: bool = False) -> None:
    with MemoClient(session, SPACE, preload=False, prefetch=False) as writer:
        writer.record_many(writer.new_observation(k, POINTS, hit, True, 50.0, "r1", False)
                           for k in keys)
        assert writer.flush()


def _ask(session: Any, verb: str, payload: bytes) -> bytes:
    return request(session, KEYS.memo(SPACE.name, verb), payload, timeout_s=5.0)


def test_both_memo_versions_answer_the_same_entries(store: InProcessStore, session: Any) -> None:
    _fill(session, [(1, 2, 3), (4, 5, 6)])
    _fill(session, [(1, 2, 3)], hit=True)
    asked = [(4, 5, 6), (0, 0, 0), (1, 2, 3)]
    maps = Entries.decode(_ask(session, "lookup", Lookup(SPACE.name, tuple(asked)).encode()),
                          SPACE)
    flat = np.array([SPACE.index(k) for k in asked], "<i8")
    payload = _ask(session, "lookup", pack("memo_lookup", {  # as a plain msgpack client would
        "space": SPACE.name, "memo_v": [1, 1], "flat": flat.tobytes()}))
    assert msgpack.unpackb(payload)["type"] == "memo_columns"
    columns = EntryColumns.decode(payload, SPACE)
    assert columns.entries(SPACE) == list(maps.entries)
    assert maps.entries[2] is not None and maps.entries[2].count == 2 and maps.entries[2].hit
    scan = EntryColumns.decode(_ask(session, "scan", Scan(SPACE.name, columnar=True).encode()),
                               SPACE)
    assert scan.entries(SPACE) == [maps.entries[2], maps.entries[0]]


@pytest.mark.parametrize(("body", "code"), [
    ({"memo_v": [2, 0], "flat": b""}, "version"),
    ({"memo_v": [1, 1], "flat": b"\x00" * 9}, "bad_request"),
    ({"memo_v": [1, 1], "flat": np.array([SPACE.capacity], "<i8").tobytes()}, "bad_request"),
    ({"memo_v": [1, 1]}, "bad_request"),
])
def test_bad_columnar_look_ups_are_refused_with_a_reason(store: InProcessStore, session: Any,
                                                         body: dict[str, Any], code: str) -> None:
    _fill(session, [(1, 1, 1)])
    with pytest.raises(MemoRequestError) as refused:
        _ask(session, "lookup", pack("memo_lookup", {"space": SPACE.name, **body}))
    assert refused.value.code == code and refused.value.reason


def test_the_client_caches_columns_and_builds_entries_when_read(store: InProcessStore,
                                                                session: Any) -> None:
    known = [(1, 2, 3), (2, 2, 2), (3, 3, 3)]
    _fill(session, known[:2])
    _fill(session, known[2:], hit=True)
    with MemoClient(session, SPACE, preload=False, prefetch=False) as reader:
        found = reader.fetch(np.array([*known, (9, 9, 9)]))
        assert found.tolist() == [True, True, True, False] and reader.entries == 3
        assert reader.store_lookups == 1
        assert store.storage is not None
        assert [reader.peek(k) for k in known] == store.storage.lookup(SPACE.name,
                                                                         tuple(known))
        grid = reader.free_grid()
        assert grid[2, 2, 2] and not grid[3, 3, 3] and not grid[9, 9, 9]
        assert reader.get((9, 9, 9)) is None and reader.store_lookups == 2
        with pytest.raises(Exception, match="off the grid"):
            reader.fetch([(0, 0, 60)])  # would alias (0, 1, 0) as a flat index


def test_a_reply_never_replaces_a_newer_cached_entry(store: InProcessStore,
                                                     session: Any) -> None:
    _fill(session, [(5, 5, 5)])
    with MemoClient(session, SPACE, preload=True, prefetch=False) as reader:
        _fill(session, [(5, 5, 5)])
        seen = reader.peek((5, 5, 5))
        assert seen is not None  # a count of 2 once the event arrived, else 1
        reader.fetch([(5, 5, 5)])
        assert reader.peek((5, 5, 5)).count == 2  # type: ignore[union-attr]
        assert reader.lookup([(5, 5, 5), (6, 6, 6)])[1] is None


class _MemoOneZeroService(MemoService):
    """A store that speaks memo protocol 1.0 only: look-ups and scans in entry maps."""

    def _lookup(self, space: str, payload: bytes) -> bytes:
        message = Lookup.decode(payload, self.storage.spec(space))
        return Entries(space, tuple(self.storage.lookup(space, message.keys))).encode()

    def _scan(self, space: str, payload: bytes) -> bytes:
        message = Scan.decode(payload)
        entries, after = self.storage.scan(space, message.after, message.limit)
        return Entries(space, tuple(entries), next=after).encode()


def test_the_client_falls_back_to_a_memo_one_zero_store(router: str, tmp_path: Path,
                                                       caplog: Any) -> None:
    with open_session("client", connect=[router]) as server, \
            open_session("client", connect=[router]) as session:
        caplog.set_level(logging.INFO, logger="memo_store")
        storage = MemoStorage(tmp_path / "memo.db")
        service = _MemoOneZeroService(server, storage).start()
        try:
            _fill(session, [(1, 2, 3)])
            with MemoClient(session, SPACE, preload=True, prefetch=False) as reader:
                assert reader.entries == 1  # the scan was answered in maps
                assert reader.fetch([(1, 2, 3), (3, 2, 1)]).tolist() == [True, False]
                assert reader.lookup([(1, 2, 3)])[0].count == 1  # type: ignore[union-attr]
        finally:
            service.close()
            storage.close()
    assert "speaks memo protocol 1.0" in caplog.text
