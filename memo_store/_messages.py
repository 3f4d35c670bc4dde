"""The memo store's messages, in the fleet's versioned msgpack envelope (``schemas.pack``).

Requests that must not be lost (open, look-up, scan, observe, report, stats) are zenoh queries
answered with one reply; new observations are announced with a put on the space's ``events``
key. Every decoder validates types, ranges, shapes and sizes against the space and raises
:class:`schemas.SchemaError` with the reason. Field by field documentation is in
docs/protocol.md, section "Memo store".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from schemas import Fields, ProtocolVersionError, SchemaError, is_name, pack, unpack

from ._counters import Counters
from ._space import SpaceSpec

__all__ = [
    "MAX_KEYS",
    "MAX_OBSERVATIONS",
    "MAX_SCAN",
    "MEMO_VERSION",
    "Entries",
    "Entry",
    "Lookup",
    "MemoEvent",
    "Observation",
    "Observe",
    "ObserveAck",
    "OpenSpace",
    "Report",
    "ReportAck",
    "Scan",
    "SpaceInfo",
    "StatsReply",
    "StatsRequest",
]

MAX_KEYS = 4096
"""Most keys in one look-up."""
MAX_OBSERVATIONS = 1024
"""Most observations in one observe request."""
MAX_SCAN = 8192
"""Most entries in one scan reply."""
MAX_COORD = 1e6
"""Largest absolute image coordinate accepted, px."""
MAX_DISTANCE = 1e7
"""Largest distance accepted, px."""
MAX_TIME = 1e11
"""Latest time accepted, s since the Unix epoch."""

MEMO_VERSION = (1, 1)
"""(major, minor) of the memo protocol, sent as ``memo_v`` by requests that use its additions
(1.1: columnar look-up and scan replies); a request without ``memo_v`` is memo protocol 1.0."""

Points = tuple[tuple[float, float], ...]


def memo_minor(f: Fields) -> int:
    """The memo protocol minor version a request asks for (0 without ``memo_v``); another
    major version is refused."""
    version = f.data.get("memo_v")
    if version is None:
        return 0
    if (not isinstance(version, list) or len(version) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0
                       for x in version)):
        raise ProtocolVersionError(f"{f.where}: 'memo_v' must be [major, minor], got "
                                   f"{str(version)[:40]}; this store speaks memo protocol "
                                   f"{list(MEMO_VERSION)}")
    if version[0] != MEMO_VERSION[0]:
        raise ProtocolVersionError(f"memo protocol {version[0]}.{version[1]} is not compatible "
                                   f"with {MEMO_VERSION[0]}.{MEMO_VERSION[1]}; upgrade the older "
                                   "peer")
    return int(version[1])


def _points(value: Any, spec: SpaceSpec, where: str) -> Points:
    if not isinstance(value, list) or len(value) != spec.marks:
        raise SchemaError(f"{where}: 'points' must be {spec.marks} [x, y] pairs for space "
                          f"{spec.name!r}")
    out = []
    for i, pair in enumerate(value):
        if (not isinstance(pair, list) or len(pair) != 2
                or not all(_coordinate(v) for v in pair)):
            raise SchemaError(f"{where}: points[{i}] must be [x, y] with finite |x|, |y| <= "
                              f"{MAX_COORD:g} px, got {str(pair)[:40]}")
        out.append((float(pair[0]), float(pair[1])))
    return tuple(out)


def _coordinate(value: Any) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value) and abs(value) <= MAX_COORD)


def _wire_points(points: Points) -> list[list[float]]:
    return [[x, y] for x, y in points]


def _ids(values: list[Any], where: str) -> tuple[str, ...]:
    if not all(isinstance(v, str) and 0 < len(v) <= 128 for v in values):
        raise SchemaError(f"{where}: must hold observation ids (strings of 1..128 characters)")
    return tuple(values)


@dataclass(frozen=True)
class Observation:
    """One look at the effect of a configuration by one robot at one time."""

    obs_id: str
    """Unique id chosen by the observer; the store keeps each id once (idempotent writes)."""
    key: tuple[int, ...]
    """Configuration, servo positions."""
    points: Points
    """Image positions of the marks, px."""
    hit: bool
    """The configuration collides (with an obstacle or the image border)."""
    see: bool
    """The target is in line of sight from the end effector."""
    distance: float
    """End effector to target, px."""
    robot: str
    """Id of the robot that observed."""
    physical: bool
    """Observed by a physical robot (False: a simulator)."""
    time: float
    """When it was observed, s since the Unix epoch."""

    def to_wire(self) -> dict[str, Any]:
        return {"obs_id": self.obs_id, "key": list(self.key),
                "points": _wire_points(self.points), "hit": self.hit, "see": self.see,
                "distance": self.distance, "robot": self.robot, "physical": self.physical,
                "time": self.time}

    @classmethod
    def from_wire(cls, value: Any, spec: SpaceSpec, where: str) -> Observation:
        f = Fields(value, where)
        return cls(obs_id=f.str("obs_id", max_len=128, pattern=_is_id),
                   key=spec.check_key(f.data.get("key"), f"{where}.key"),
                   points=_points(f.data.get("points"), spec, where),
                   hit=f.bool("hit"), see=f.bool("see"),
                   distance=f.float("distance", lo=0.0, hi=MAX_DISTANCE),
                   robot=f.str("robot", max_len=64, pattern=is_name),
                   physical=f.bool("physical"),
                   time=f.float("time", lo=0.0, hi=MAX_TIME))


def _is_id(value: str) -> bool:
    return 0 < len(value) <= 128 and value.isascii() and all(
        c.isalnum() or c in "-_.:" for c in value)


@dataclass(frozen=True)
class Entry:
    """What the memo knows of one key: every observation of it, summarised."""

    key: tuple[int, ...]
    """Configuration, servo positions."""
    points: Points
    """Mean image positions of the marks over all observations, px."""
    hit: bool
    """At least half the observations collided (a tie counts as a collision)."""
    see: bool
    """More than half the observations saw the target."""
    distance: float
    """Mean end effector to target distance, px."""
    count: int
    """Observations of this key."""
    hits: int
    """Observations that collided."""
    sees: int
    """Observations that saw the target."""
    spread: float
    """Root mean square distance of the observed marks from their mean, px (0 for one)."""
    first_robot: str
    """Robot of the first observation."""
    first_time: float
    """Time of the first observation, s since the Unix epoch."""
    last_robot: str
    """Robot of the latest observation."""
    last_time: float
    """Time of the latest observation, s since the Unix epoch."""

    @classmethod
    def of(cls, obs: Observation) -> Entry:
        """The entry of a key seen once."""
        return cls(key=obs.key, points=obs.points, hit=obs.hit, see=obs.see,
                   distance=obs.distance, count=1, hits=int(obs.hit), sees=int(obs.see),
                   spread=0.0, first_robot=obs.robot, first_time=obs.time,
                   last_robot=obs.robot, last_time=obs.time)

    def to_wire(self) -> dict[str, Any]:
        return {"key": list(self.key), "points": _wire_points(self.points), "hit": self.hit,
                "see": self.see, "distance": self.distance, "count": self.count,
                "hits": self.hits, "sees": self.sees, "spread": self.spread,
                "first_robot": self.first_robot, "first_time": self.first_time,
                "last_robot": self.last_robot, "last_time": self.last_time}

    @classmethod
    def from_wire(cls, value: Any, spec: SpaceSpec, where: str) -> Entry:
        f = Fields(value, where)
        count = f.int("count", lo=1, hi=2**62)
        return cls(key=spec.check_key(f.data.get("key"), f"{where}.key"),
                   points=_points(f.data.get("points"), spec, where),
                   hit=f.bool("hit"), see=f.bool("see"),
                   distance=f.float("distance", lo=0.0, hi=MAX_DISTANCE), count=count,
                   hits=f.int("hits", lo=0, hi=count), sees=f.int("sees", lo=0, hi=count),
                   spread=f.float("spread", lo=0.0, hi=MAX_DISTANCE),
                   first_robot=f.str("first_robot", max_len=64),
                   first_time=f.float("first_time", lo=0.0, hi=MAX_TIME),
                   last_robot=f.str("last_robot", max_len=64),
                   last_time=f.float("last_time", lo=0.0, hi=MAX_TIME))


def _space_name(f: Fields) -> str:
    return f.str("space", max_len=64, pattern=is_name)


@dataclass(frozen=True)
class OpenSpace:
    """Declare a space, or check that an existing one has the same spec (query ``open``)."""

    TYPE: ClassVar[str] = "memo_open"
    spec: SpaceSpec
    """The space."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"space": self.spec.to_wire()})

    @classmethod
    def decode(cls, payload: bytes) -> OpenSpace:
        f = unpack(payload, cls.TYPE)
        return cls(spec=SpaceSpec.from_wire(f.data.get("space"), "memo_open.space"))


@dataclass(frozen=True)
class SpaceInfo:
    """The reply to ``open``: the space as stored."""

    TYPE: ClassVar[str] = "memo_space"
    spec: SpaceSpec
    """The space."""
    entries: int
    """Distinct keys observed."""
    observations: int
    """Observations stored."""
    created: float
    """When the space was first declared, s since the Unix epoch."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"space": self.spec.to_wire(), "entries": self.entries,
                                "observations": self.observations, "created": self.created})

    @classmethod
    def decode(cls, payload: bytes) -> SpaceInfo:
        f = unpack(payload, cls.TYPE)
        return cls(spec=SpaceSpec.from_wire(f.data.get("space"), "memo_space.space"),
                   entries=f.int("entries", lo=0, hi=2**62),
                   observations=f.int("observations", lo=0, hi=2**62),
                   created=f.float("created", lo=0.0, hi=MAX_TIME))


@dataclass(frozen=True)
class Lookup:
    """Ask for the entries of up to ``MAX_KEYS`` keys (query ``lookup``)."""

    TYPE: ClassVar[str] = "memo_lookup"
    space: str
    """Space name (must match the key expression's)."""
    keys: tuple[tuple[int, ...], ...]
    """Keys wanted."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"space": self.space, "keys": [list(k) for k in self.keys]})

    @classmethod
    def decode(cls, payload: bytes, spec: SpaceSpec) -> Lookup:
        return cls.from_fields(unpack(payload, cls.TYPE), spec)

    @classmethod
    def from_fields(cls, f: Fields, spec: SpaceSpec) -> Lookup:
        keys = f.list("keys", max_len=MAX_KEYS)
        return cls(space=_space_name(f), keys=tuple(
            spec.check_key(k, f"memo_lookup.keys[{i}]") for i, k in enumerate(keys)))


@dataclass(frozen=True)
class Scan:
    """Page through a space's entries in key order (query ``scan``)."""

    TYPE: ClassVar[str] = "memo_scan"
    space: str
    """Space name."""
    after: int = -1
    """Return keys whose flat index is above this (-1: from the first)."""
    limit: int = MAX_SCAN
    """Most entries wanted, 1..MAX_SCAN."""
    columnar: bool = False
    """Ask for the reply as :class:`EntryColumns` (memo protocol 1.1); else :class:`Entries`."""

    def encode(self) -> bytes:
        body: dict[str, Any] = {"space": self.space, "after": self.after, "limit": self.limit}
        if self.columnar:
            body["memo_v"] = list(MEMO_VERSION)
        return pack(self.TYPE, body)

    @classmethod
    def decode(cls, payload: bytes) -> Scan:
        f = unpack(payload, cls.TYPE)
        return cls(space=_space_name(f), after=f.int("after", lo=-1, hi=2**62, default=-1),
                   limit=f.int("limit", lo=1, hi=MAX_SCAN, default=MAX_SCAN),
                   columnar=memo_minor(f) >= 1)


@dataclass(frozen=True)
class Entries:
    """The reply to ``lookup`` (one item per key, None when unknown) and to ``scan``."""

    TYPE: ClassVar[str] = "memo_entries"
    space: str
    """Space name."""
    entries: tuple[Entry | None, ...]
    """Look-up: aligned with the keys asked; scan: the entries found, in key order."""
    next: int = -1
    """Scan: pass as ``after`` for the next page (-1: no more); look-up: -1."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"space": self.space, "next": self.next, "entries": [
            None if e is None else e.to_wire() for e in self.entries]})

    @classmethod
    def decode(cls, payload: bytes, spec: SpaceSpec) -> Entries:
        return cls.from_fields(unpack(payload, cls.TYPE), spec)

    @classmethod
    def from_fields(cls, f: Fields, spec: SpaceSpec) -> Entries:
        items = f.list("entries", max_len=max(MAX_KEYS, MAX_SCAN))
        return cls(space=_space_name(f), next=f.int("next", lo=-1, hi=2**62, default=-1),
                   entries=tuple(None if item is None else Entry.from_wire(
                       item, spec, f"memo_entries.entries[{i}]") for i, item in enumerate(items)))


@dataclass(frozen=True)
class Observe:
    """Store observations (query ``observe``); the reply :class:`ObserveAck` is the ack."""

    TYPE: ClassVar[str] = "memo_observe"
    space: str
    """Space name."""
    observations: tuple[Observation, ...]
    """1..MAX_OBSERVATIONS observations."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"space": self.space,
                                "observations": [o.to_wire() for o in self.observations]})

    @classmethod
    def decode(cls, payload: bytes, spec: SpaceSpec) -> Observe:
        f = unpack(payload, cls.TYPE)
        items = f.list("observations", max_len=MAX_OBSERVATIONS)
        if not items:
            raise SchemaError("memo_observe: 'observations' is empty; send at least one")
        observations = tuple(Observation.from_wire(item, spec, f"memo_observe.observations[{i}]")
                             for i, item in enumerate(items))
        return cls(space=_space_name(f), observations=observations)


@dataclass(frozen=True)
class ObserveAck:
    """Every observation id sent is in exactly one list."""

    TYPE: ClassVar[str] = "memo_observe_ack"
    accepted: tuple[str, ...] = ()
    """Stored now (durably: the reply is sent after the commit)."""
    duplicate: tuple[str, ...] = ()
    """Stored before, ignored now."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"accepted": list(self.accepted),
                                "duplicate": list(self.duplicate)})

    @classmethod
    def decode(cls, payload: bytes) -> ObserveAck:
        f = unpack(payload, cls.TYPE)
        return cls(accepted=_ids(f.list("accepted", max_len=MAX_OBSERVATIONS, default=[]),
                                 "memo_observe_ack.accepted"),
                   duplicate=_ids(f.list("duplicate", max_len=MAX_OBSERVATIONS, default=[]),
                                  "memo_observe_ack.duplicate"))


@dataclass(frozen=True)
class MemoEvent:
    """Put on ``events`` for each new observation: the key's entry after it was stored."""

    TYPE: ClassVar[str] = "memo_event"
    space: str
    """Space name."""
    obs_id: str
    """The new observation's id."""
    robot: str
    """The robot that observed."""
    entry: Entry
    """The key's entry including the new observation."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"space": self.space, "obs_id": self.obs_id,
                                "robot": self.robot, "entry": self.entry.to_wire()})

    @classmethod
    def decode(cls, payload: bytes, spec: SpaceSpec) -> MemoEvent:
        f = unpack(payload, cls.TYPE)
        return cls(space=_space_name(f), obs_id=f.str("obs_id", max_len=128),
                   robot=f.str("robot", max_len=64),
                   entry=Entry.from_wire(f.data.get("entry"), spec, "memo_event.entry"))


@dataclass(frozen=True)
class Report:
    """Add one client's counter increments to a space, exactly once (query ``report``)."""

    TYPE: ClassVar[str] = "memo_report"
    space: str
    """Space name."""
    client: str
    """Reporting client's id."""
    seq: int
    """1, 2, 3, ... per client; the store applies each sequence number once."""
    counters: Counters
    """Increments since the client's previous report."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"space": self.space, "client": self.client, "seq": self.seq,
                                "counters": self.counters.to_wire()})

    @classmethod
    def decode(cls, payload: bytes) -> Report:
        f = unpack(payload, cls.TYPE)
        return cls(space=_space_name(f), client=f.str("client", max_len=64, pattern=is_name),
                   seq=f.int("seq", lo=1, hi=2**62),
                   counters=Counters.from_wire(f.data.get("counters"), "memo_report.counters"))


@dataclass(frozen=True)
class ReportAck:
    """The store has the report (now, or already before when ``duplicate``)."""

    TYPE: ClassVar[str] = "memo_report_ack"
    client: str
    """The reporting client's id."""
    seq: int
    """The report's sequence number."""
    duplicate: bool = False
    """The sequence number had been applied before; nothing was added now."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"client": self.client, "seq": self.seq,
                                "duplicate": self.duplicate})

    @classmethod
    def decode(cls, payload: bytes) -> ReportAck:
        f = unpack(payload, cls.TYPE)
        return cls(client=f.str("client", max_len=64), seq=f.int("seq", lo=1, hi=2**62),
                   duplicate=f.bool("duplicate", default=False))


@dataclass(frozen=True)
class StatsRequest:
    """Ask for statistics (query ``<prefix>/memo/stats``)."""

    TYPE: ClassVar[str] = "memo_stats_request"
    space: str = ""
    """Only this space ('' for all)."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"space": self.space})

    @classmethod
    def decode(cls, payload: bytes) -> StatsRequest:
        f = unpack(payload, cls.TYPE)
        space = f.str("space", max_len=64, default="")
        if space and not is_name(space):
            raise SchemaError(f"memo_stats_request: {space!r} is not a space name")
        return cls(space=space)


@dataclass(frozen=True)
class StatsReply:
    """Totals and per-space statistics; ``body`` is the object ``evofleet memo stats --json``
    prints (see :func:`memo_store.query_stats`)."""

    TYPE: ClassVar[str] = "memo_stats"
    body: dict[str, Any] = field(default_factory=dict)
    """``{"totals": {...}, "spaces": {name: {...}}}``."""

    def encode(self) -> bytes:
        return pack(self.TYPE, self.body)

    @classmethod
    def decode(cls, payload: bytes) -> StatsReply:
        f = unpack(payload, cls.TYPE)
        f.map("totals")
        spaces = f.map("spaces")
        for name in spaces.data:
            spaces.map(name)
        return cls(body={"totals": f.data["totals"], "spaces": spaces.data})
