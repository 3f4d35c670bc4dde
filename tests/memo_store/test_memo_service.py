"""The store over zenoh: acknowledged writes, events, refusals with a reason, kinds kept apart."""

from __future__ import annotations

import time
from typing import Any

import msgpack
import pytest
import zenoh

from memo_store import (
    Entries,
    Lookup,
    MemoEvent,
    MemoRequestError,
    ObserveAck,
    OpenSpace,
    SpaceInfo,
    query_stats,
    request,
)
from schemas import ErrorReply, Keys, pack

from .conftest import PHYSICAL, SPACE, InProcessStore, observation_wire

pytestmark = pytest.mark.integration
KEYS = Keys()


def _ask(session: Any, space: str, verb: str, payload: bytes) -> bytes:
    return request(session, KEYS.memo(space, verb), payload, timeout_s=5.0)


def _open(session: Any, spec: Any) -> SpaceInfo:
    return SpaceInfo.decode(_ask(session, spec.name, "open", OpenSpace(spec).encode()))


def _observe(session: Any, space: str, *observations: dict[str, Any]) -> ObserveAck:
    payload = pack("memo_observe", {"space": space, "observations": list(observations)})
    return ObserveAck.decode(_ask(session, space, "observe", payload))


def _refusal(session: Any, space: str, verb: str, payload: bytes) -> MemoRequestError:
    with pytest.raises(MemoRequestError) as refused:
        _ask(session, space, verb, payload)
    return refused.value


def test_observations_are_acknowledged_and_looked_up(store: InProcessStore, session: Any) -> None:
    assert _open(session, SPACE).entries == 0
    ack = _observe(session, SPACE.name, observation_wire([1, 2, 3], "r1:a"),
                   observation_wire([1, 2, 4], "r1:b"))
    assert ack.accepted == ("r1:a", "r1:b") and ack.duplicate == ()
    again = _observe(session, SPACE.name, observation_wire([1, 2, 3], "r1:a"))
    assert again.accepted == () and again.duplicate == ("r1:a",)
    reply = Entries.decode(_ask(session, SPACE.name, "lookup", Lookup(
        SPACE.name, ((1, 2, 3), (5, 5, 5), (1, 2, 4))).encode()), SPACE)
    assert [e and e.key for e in reply.entries] == [(1, 2, 3), None, (1, 2, 4)]
    assert reply.entries[0] is not None and reply.entries[0].count == 1
    assert _open(session, SPACE).entries == 2


def test_each_new_observation_is_announced_once(store: InProcessStore, session: Any) -> None:
    _open(session, SPACE)
    key = KEYS.memo(SPACE.name, "events")
    events = session.declare_subscriber(key, zenoh.handlers.FifoChannel(64))
    # Puts before the subscription has reached the router reach no one: the store's session
    # puts a marker until one arrives.
    deadline = time.monotonic() + 10.0
    while _next_payload(events, timeout=0.1) != READY:
        assert time.monotonic() < deadline, "the subscription never reached the router"
        store.session.put(key, READY)
    _observe(session, SPACE.name, observation_wire([7, 7, 7], "r1:a"))
    _observe(session, SPACE.name, observation_wire([7, 7, 7], "r1:a"),
             observation_wire([7, 7, 7], "r2:b", robot="r2"))
    # The store announces before it acknowledges, on its own session: a marker put there after
    # the acknowledgement arrives after every announcement of the two observes.
    store.session.put(key, END)
    payloads = []
    while (payload := _next_payload(events, timeout=5.0)) != END:
        assert payload is not None, "the end marker never arrived"
        payloads.append(payload)
    events.undeclare()
    received = [MemoEvent.decode(payload, SPACE) for payload in payloads if payload != READY]
    assert [(e.obs_id, e.entry.count) for e in received] == [("r1:a", 1), ("r2:b", 2)]


READY, END = b"ready", b"end"
"""Markers put on the events key next to the store's announcements."""


def _next_payload(subscriber: Any, timeout: float) -> bytes | None:
    """The payload of the next sample ``subscriber`` receives within ``timeout`` s, if any."""
    deadline = time.monotonic() + timeout
    while (sample := subscriber.handler.try_recv()) is None:
        if time.monotonic() > deadline:
            return None
        time.sleep(0.005)
    return bytes(sample.payload.to_bytes())


def _stored(session: Any) -> int:
    return int(query_stats(session)["totals"]["observations"])


@pytest.mark.parametrize("key, reason", [([1, 2], "must be 3 integers"),
                                         ([1, 2, 60], "out of range"),
                                         ([-1, 0, 0], "out of range"),
                                         ([0.5, 0, 0], "must be 3 integers")])
def test_bad_keys_are_refused_and_nothing_is_stored(store: InProcessStore, session: Any,
                                                    key: list[Any], reason: str) -> None:
    _open(session, SPACE)
    good = observation_wire([0, 0, 0], "r1:good")
    payload = pack("memo_observe", {"space": SPACE.name,
                                    "observations": [good, observation_wire(key, "r1:bad")]})
    refused = _refusal(session, SPACE.name, "observe", payload)
    assert refused.code == "bad_request" and reason in refused.reason
    assert _stored(session) == 0  # not even the good one of the batch


def test_bad_values_are_refused(store: InProcessStore, session: Any) -> None:
    _open(session, SPACE)
    for points in ([[0.0, 0.0]] * 3, [[float("inf"), 0.0]] * 4, [[2e6, 1.0]] * 4):
        payload = pack("memo_observe", {"space": SPACE.name, "observations": [
            observation_wire([0, 0, 0], points=points)]})
        assert "points" in _refusal(session, SPACE.name, "observe", payload).reason
    assert _stored(session) == 0


def test_an_unknown_space_is_refused(store: InProcessStore, session: Any) -> None:
    payload = pack("memo_observe", {"space": "no.such", "observations": [
        observation_wire([0, 0, 0])]})
    refused = _refusal(session, "no.such", "observe", payload)
    assert refused.code == "unknown_space" and "open" in refused.reason
    assert query_stats(session)["spaces"] == {}


def test_a_message_for_another_space_than_its_key_is_refused(store: InProcessStore,
                                                             session: Any) -> None:
    _open(session, SPACE)
    _open(session, PHYSICAL)
    payload = pack("memo_observe", {"space": PHYSICAL.name, "observations": [
        observation_wire([0, 0, 0], physical=True)]})
    assert "names space" in _refusal(session, SPACE.name, "observe", payload).reason
    assert _stored(session) == 0


def test_wrong_version_and_malformed_bytes_are_refused(store: InProcessStore,
                                                       session: Any) -> None:
    _open(session, SPACE)
    old = msgpack.packb({"v": [0, 9], "type": "memo_lookup", "space": SPACE.name, "keys": []})
    assert _refusal(session, SPACE.name, "lookup", old).code == "version"
    for junk in (b"\xc1", b"", msgpack.packb([1, 2, 3])):
        assert _refusal(session, SPACE.name, "lookup", junk).code == "bad_request"
    # the error payload itself is a well-formed ErrorReply
    replies = list(session.get(KEYS.memo(SPACE.name, "observe"), payload=b"\xc1", timeout=5.0))
    assert ErrorReply.decode(bytes(replies[0].err.payload.to_bytes())).reason


def test_simulated_observations_never_enter_or_answer_a_physical_space(
        store: InProcessStore, session: Any) -> None:
    _open(session, SPACE)
    _open(session, PHYSICAL)
    sim = observation_wire([3, 3, 3], "sim:a", physical=False)
    refused = _refusal(session, PHYSICAL.name, "observe", pack(
        "memo_observe", {"space": PHYSICAL.name, "observations": [sim]}))
    assert "simulated" in refused.reason
    assert _observe(session, SPACE.name, sim).accepted == ("sim:a",)
    physical = observation_wire([3, 3, 3], "arm:a", physical=True)
    assert "physical" in _refusal(session, SPACE.name, "observe", pack(
        "memo_observe", {"space": SPACE.name, "observations": [physical]})).reason
    reply = Entries.decode(_ask(session, PHYSICAL.name, "lookup", Lookup(
        PHYSICAL.name, ((3, 3, 3),)).encode()), PHYSICAL)
    assert reply.entries == (None,)
    stats = query_stats(session)["spaces"]
    assert stats[PHYSICAL.name]["entries"] == 0 and stats[SPACE.name]["entries"] == 1


def test_a_space_name_is_bound_to_one_spec(store: InProcessStore, session: Any) -> None:
    _open(session, SPACE)
    other = OpenSpace(type(SPACE)(name=SPACE.name, world="elsewhere")).encode()
    assert _refusal(session, SPACE.name, "open", other).code == "conflict"


def test_stats_of_one_space_and_of_an_unknown_one(store: InProcessStore, session: Any) -> None:
    _open(session, SPACE)
    _open(session, PHYSICAL)
    one = query_stats(session, space=SPACE.name)
    assert list(one["spaces"]) == [SPACE.name] and one["totals"]["capacity"] == 216_000
    with pytest.raises(MemoRequestError) as refused:
        query_stats(session, space="no.such")
    assert refused.value.code == "unknown_space"
