"""Memo spaces and messages: key numbering, round trips, and refusal of bad input."""

from __future__ import annotations

import msgpack
import pytest

from memo_store import (
    Counters,
    Entries,
    Entry,
    Lookup,
    Observation,
    Observe,
    ObserveAck,
    OpenSpace,
    Report,
    SpaceSpec,
    StatsRequest,
)
from schemas import ProtocolVersionError, SchemaError, pack

from .conftest import SPACE, observation_wire


def test_keys_number_the_whole_grid_once() -> None:
    spec = SpaceSpec(name="tiny", dof=3, positions=4)
    indices = [spec.index((a, b, c)) for a in range(4) for b in range(4) for c in range(4)]
    assert sorted(indices) == list(range(spec.capacity))
    assert all(spec.key(spec.index(k)) == k for k in [(0, 0, 0), (3, 2, 1), (1, 3, 0)])
    assert SPACE.capacity == 60 ** 3


@pytest.mark.parametrize("kwargs", [{"name": "has space"}, {"name": ""}, {"name": "a/b"},
                                    {"name": "x", "dof": 0}, {"name": "x", "positions": 1},
                                    {"name": "x", "dof": 32, "positions": 65536}])
def test_bad_space_specs_are_refused(kwargs: dict[str, object]) -> None:
    with pytest.raises(SchemaError):
        SpaceSpec(**kwargs)  # type: ignore[arg-type]


def _observation(**changes: object) -> Observation:
    wire = {**observation_wire([30, 30, 30]), **changes}
    return Observation.from_wire(wire, SPACE, "test")


def test_messages_round_trip() -> None:
    obs = _observation()
    assert Observe.decode(Observe(SPACE.name, (obs,)).encode(), SPACE).observations == (obs,)
    entry = Entry.of(obs)
    reply = Entries(SPACE.name, (entry, None), next=-1)
    assert Entries.decode(reply.encode(), SPACE) == reply
    assert OpenSpace.decode(OpenSpace(SPACE).encode()).spec == SPACE
    lookup = Lookup(SPACE.name, ((1, 2, 3), (59, 0, 0)))
    assert Lookup.decode(lookup.encode(), SPACE) == lookup
    ack = ObserveAck(accepted=("a",), duplicate=("b",))
    assert ObserveAck.decode(ack.encode()) == ack
    report = Report(SPACE.name, "c-1", 3, Counters(lookups=5, hits=4, misses=1,
                                                   robot_time_s=1.5))
    assert Report.decode(report.encode()) == report
    assert StatsRequest.decode(StatsRequest("x.y").encode()).space == "x.y"


@pytest.mark.parametrize("key", [[1, 2], [1, 2, 3, 4], [60, 0, 0], [-1, 0, 0], [1.5, 0, 0],
                                 [True, 0, 0], "1,2,3", None])
def test_keys_of_wrong_shape_or_range_are_refused(key: object) -> None:
    with pytest.raises(SchemaError, match="key"):
        Observation.from_wire(observation_wire(key), SPACE, "test")  # type: ignore[arg-type]
    with pytest.raises(SchemaError, match="key"):
        Lookup.decode(pack("memo_lookup", {"space": SPACE.name, "keys": [key]}), SPACE)


@pytest.mark.parametrize("points", [[[0.0, 0.0]] * 3, [[0.0, 0.0]] * 5, [[0.0]] * 4,
                                    [[float("nan"), 0.0]] * 4, [[1e7, 0.0]] * 4,
                                    [["a", 0.0]] * 4])
def test_effects_of_wrong_shape_or_range_are_refused(points: object) -> None:
    with pytest.raises(SchemaError, match="points"):
        Observation.from_wire(observation_wire([1, 2, 3], points=points), SPACE, "test")


@pytest.mark.parametrize("change", [{"distance": -1.0}, {"distance": float("inf")},
                                    {"hit": 1}, {"robot": "a b"}, {"obs_id": ""},
                                    {"time": -5.0}])
def test_other_bad_fields_are_refused(change: dict[str, object]) -> None:
    with pytest.raises(SchemaError):
        _observation(**change)


def test_other_major_version_and_bad_bytes_are_refused() -> None:
    body = {"v": [2, 0], "type": "memo_lookup", "space": SPACE.name, "keys": []}
    with pytest.raises(ProtocolVersionError):
        Lookup.decode(msgpack.packb(body), SPACE)
    with pytest.raises(SchemaError):
        Lookup.decode(b"\xc1\xff", SPACE)
    with pytest.raises(SchemaError, match="empty"):
        Observe.decode(pack("memo_observe", {"space": SPACE.name, "observations": []}), SPACE)


def test_reports_must_add_up() -> None:
    bad = {"lookups": 3, "hits": 1, "misses": 1}
    with pytest.raises(SchemaError, match="must equal lookups"):
        Report.decode(pack("memo_report", {"space": "s", "client": "c", "seq": 1,
                                           "counters": bad}))
    with pytest.raises(SchemaError):
        Report.decode(pack("memo_report", {"space": "s", "client": "c", "seq": 0,
                                           "counters": {}}))
