"""The columnar look-up codec (memo protocol 1.1): round trips, and refusal of bad payloads."""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np
import pytest

from memo_store import (
    MAX_KEYS,
    MEMO_VERSION,
    Entry,
    EntryColumns,
    FlatLookup,
    Lookup,
    Scan,
    SpaceSpec,
    max_batch,
)
from memo_store._columns import decode_entries_reply, decode_lookup
from memo_store._index import SpaceIndex
from schemas import ProtocolVersionError, SchemaError, pack

from .conftest import SPACE


def _entry(key: tuple[int, ...], count: int = 1, hits: int = 0, robot: str = "r1",
           dx: float = 0.0) -> Entry:
    return Entry(key=key, points=tuple((10.0 * i + dx, -20.5 * i) for i in range(SPACE.marks)),
                 hit=2 * hits >= count, see=True, distance=42.25 + dx, count=count, hits=hits,
                 sees=count, spread=0.5 * (count - 1), first_robot="r0", first_time=100.0,
                 last_robot=robot, last_time=200.0 + count)


def _index(*entries: Entry) -> SpaceIndex:
    index = SpaceIndex(SPACE)
    index.apply(entries)
    return index


def _body(payload: bytes) -> dict[str, Any]:
    body: dict[str, Any] = msgpack.unpackb(payload, raw=False)
    return body


def test_lookup_reply_round_trips_in_the_order_asked() -> None:
    known = [_entry((1, 2, 3), count=3, hits=2, robot="r2"), _entry((59, 0, 7), dx=1.5)]
    index = _index(*known)
    asked = np.array([SPACE.index((59, 0, 7)), SPACE.index((0, 0, 0)),
                      SPACE.index((1, 2, 3))], np.int64)
    reply = index.lookup(asked)
    decoded = EntryColumns.decode(reply.encode(), SPACE)
    assert decoded == reply
    assert decoded.entries(SPACE) == [known[1], None, known[0]]
    assert decoded.found is not None and decoded.found.tolist() == [True, False, True]
    decoded.check_answers(asked)
    with pytest.raises(SchemaError):
        decoded.check_answers(asked[::-1])


def test_scan_pages_round_trip_in_key_order() -> None:
    known = [_entry((a, b, 0)) for a in range(3) for b in range(3)]
    index = _index(*reversed(known))
    first = EntryColumns.decode(index.scan(-1, 4).encode(), SPACE)
    first.check_page(-1)
    rest = EntryColumns.decode(index.scan(first.next, 100).encode(), SPACE)
    rest.check_page(first.next)
    assert first.entries(SPACE) + rest.entries(SPACE) == known
    assert first.found is None and rest.next == -1
    with pytest.raises(SchemaError):
        rest.check_page(rest.next + 10**6)


def test_flat_lookup_and_scan_carry_the_memo_version() -> None:
    lookup = FlatLookup(SPACE.name, np.array([5, 0, 215_999], np.int64))
    assert _body(lookup.encode())["memo_v"] == list(MEMO_VERSION)
    assert decode_lookup(lookup.encode(), SPACE) == lookup
    old = Lookup(SPACE.name, ((1, 2, 3),))
    assert decode_lookup(old.encode(), SPACE) == old  # memo 1.0: no memo_v, entry maps
    scan = Scan(SPACE.name, after=7, limit=10, columnar=True)
    assert Scan.decode(scan.encode()) == scan
    assert Scan.decode(Scan(SPACE.name).encode()).columnar is False


def test_an_empty_reply_round_trips() -> None:
    reply = _index().lookup(np.zeros(0, np.int64))
    assert EntryColumns.decode(reply.encode(), SPACE).entries(SPACE) == []


def test_spaces_of_any_capacity_need_no_array_of_their_size() -> None:
    arm7 = SpaceSpec(name="arm7.T.ideal.sim", model="arm7", dof=7)
    index = SpaceIndex(arm7)
    far = (59, 59, 59, 59, 59, 59, 58)
    index.apply([Entry(key=far, points=((0.0, 0.0),) * 4, hit=False, see=False,
                       distance=1.0, count=1, hits=0, sees=0, spread=0.0, first_robot="r",
                       first_time=1.0, last_robot="r", last_time=1.0)])
    reply = EntryColumns.decode(index.lookup(np.array([arm7.index(far), 0])).encode(), arm7)
    assert [e and e.key for e in reply.entries(arm7)] == [far, None]
    assert index.nbytes() < 1 << 20  # 60^7 keys, one entry: nothing sized by the capacity


def _good_reply() -> dict[str, Any]:
    index = _index(_entry((1, 2, 3), count=2, hits=1), _entry((4, 5, 6)))
    asked = np.array([SPACE.index((1, 2, 3)), 7, SPACE.index((4, 5, 6))], np.int64)
    return _body(index.lookup(asked).encode())


def _f8(*values: float) -> bytes:
    return np.array(values, "<f8").tobytes()


BAD_REPLIES = {
    "count of zero": {"count": np.array([0, 1], "<i8").tobytes()},
    "hits above count": {"hits": np.array([3, 0], "<i8").tobytes()},
    "negative sees": {"sees": np.array([-1, 0], "<i8").tobytes()},
    "NaN distance": {"distance": _f8(float("nan"), 1.0)},
    "infinite point": {"points": _f8(float("inf"), *([0.0] * 15))},
    "point off the image": {"points": _f8(2e6, *([0.0] * 15))},
    "negative time": {"first_time": _f8(-1.0, 1.0)},
    "short column": {"spread": _f8(0.0)},
    "odd byte count": {"flat": b"\x00" * 15},
    "list for a column": {"flat": [1, 2]},
    "key past the capacity": {"flat": np.array([0, SPACE.capacity], "<i8").tobytes()},
    "robot index past the names": {"last_robot": np.array([0, 9], "<u4").tobytes()},
    "robot name too long": {"robots": ["r" * 65]},
    "found not matching the entries": {"found": bytes([1, 0, 0])},
    "found flag of 2": {"found": bytes([2, 0, 1])},
    "entries too many": {"entries": 3},
    "no entries count": {"entries": None},
}


@pytest.mark.parametrize("change", BAD_REPLIES.values(), ids=BAD_REPLIES.keys())
def test_malformed_replies_are_refused_with_a_reason(change: dict[str, Any]) -> None:
    body = {**_good_reply(), **change}
    body = {k: v for k, v in body.items() if v is not None}
    payload = msgpack.packb(body, use_bin_type=True)
    with pytest.raises(SchemaError) as refused:
        EntryColumns.decode(payload, SPACE)
    assert refused.value.reason


def test_the_good_reply_of_the_malformed_cases_decodes() -> None:
    reply = decode_entries_reply(msgpack.packb(_good_reply(), use_bin_type=True), SPACE)
    assert isinstance(reply, EntryColumns)
    assert [e and e.key for e in reply.entries(SPACE)] == [(1, 2, 3), None, (4, 5, 6)]


def _lookup_payload(**fields: Any) -> bytes:
    return pack("memo_lookup", {"space": SPACE.name, "memo_v": [1, 1], **fields})


@pytest.mark.parametrize("flat", [
    np.array([-1], "<i8").tobytes(), np.array([SPACE.capacity], "<i8").tobytes(),
    b"\x01\x02\x03", [[1, 2, 3]], "0", np.zeros(MAX_KEYS + 1, "<i8").tobytes()])
def test_malformed_flat_lookups_are_refused(flat: Any) -> None:
    with pytest.raises(SchemaError):
        decode_lookup(_lookup_payload(flat=flat), SPACE)


@pytest.mark.parametrize("version", [[2, 0], [1], "1.1", [1, True], [0, 9]])
def test_another_memo_major_or_a_bad_memo_version_is_a_version_error(version: Any) -> None:
    payload = _lookup_payload(memo_v=version, flat=b"")
    with pytest.raises(ProtocolVersionError):
        decode_lookup(payload, SPACE)


def test_a_newer_memo_minor_is_answered_as_its_own_major() -> None:
    payload = _lookup_payload(memo_v=[1, 9], flat=np.array([3], "<i8").tobytes())
    message = decode_lookup(payload, SPACE)
    assert isinstance(message, FlatLookup) and message.flat.tolist() == [3]


def test_batches_shrink_so_that_replies_fit_in_a_message() -> None:
    assert max_batch(SPACE) == MAX_KEYS
    wide = SpaceSpec(name="wide", marks=64)
    assert 1 <= max_batch(wide) < MAX_KEYS
    too_many = np.zeros(max_batch(wide) + 1, "<i8").tobytes()
    with pytest.raises(SchemaError, match="split the batch"):
        decode_lookup(pack("memo_lookup", {"space": "wide", "memo_v": [1, 1],
                                           "flat": too_many}), wide)


def test_mangled_payloads_raise_only_schema_errors() -> None:
    rng = np.random.default_rng(11)
    good = [msgpack.packb(_good_reply(), use_bin_type=True),
            FlatLookup(SPACE.name, np.array([1, 2, 3], np.int64)).encode()]
    refused = 0
    for case in range(600):
        payload = bytearray(good[case % 2])
        for at in rng.integers(0, len(payload), size=int(rng.integers(1, 6))):
            payload[at] = int(rng.integers(0, 256))
        try:
            if case % 2:
                decode_lookup(bytes(payload), SPACE)
            else:
                decode_entries_reply(bytes(payload), SPACE)
        except SchemaError:
            refused += 1
    assert refused > 100  # and nothing else was raised
