"""Columnar look-ups (memo protocol 1.1): keys and entries as packed little-endian arrays.

A batched look-up of thousands of keys travels as a few msgpack ``bin`` values instead of one
map per key: the request carries the keys' flat indices as one ``<i8`` array
(:class:`FlatLookup`), and the reply (:class:`EntryColumns`) one array per entry field, with a
``found`` flag per key asked. Scans asking for memo protocol 1.1 get the same reply. Requests
without ``memo_v`` are memo protocol 1.0 and are answered with :class:`Entries` as before.

Every decoder checks lengths, ranges and finiteness of whole arrays at once and raises
:class:`schemas.SchemaError` with the reason; the arrays it returns are read-only views of the
payload. Field by field documentation: docs/protocol.md, section "Memo store".
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from schemas import MAX_MESSAGE_BYTES, Fields, SchemaError, pack, unpack

from ._messages import (
    MAX_COORD,
    MAX_DISTANCE,
    MAX_KEYS,
    MAX_SCAN,
    MAX_TIME,
    MEMO_VERSION,
    Entries,
    Entry,
    Lookup,
    _space_name,
    memo_minor,
)
from ._space import SpaceSpec

__all__ = ["EntryColumns", "FlatLookup", "decode_entries_reply", "decode_lookup", "max_batch"]

_ROBOT_NAME = 64
_HEADROOM = 4096
"""Bytes of a reply besides its arrays and robot names (envelope, field names)."""
_F8, _I8, _U4, _U1 = np.dtype("<f8"), np.dtype("<i8"), np.dtype("<u4"), np.dtype("u1")
_FLOATS = {"distance": MAX_DISTANCE, "spread": MAX_DISTANCE, "first_time": MAX_TIME,
           "last_time": MAX_TIME}
"""Per-entry number columns and their largest value (the smallest is 0)."""


def max_batch(spec: SpaceSpec, most: int = MAX_KEYS) -> int:
    """Most keys of ``spec`` one columnar look-up (or scan page, ``most=MAX_SCAN``) may ask
    for so that its reply, with a distinct robot name of 64 characters for every first and
    last robot, stays under ``MAX_MESSAGE_BYTES``."""
    per_entry = 1 + 8 + 16 * spec.marks + 8 * 7 + 4 * 2 + 2 * (_ROBOT_NAME + 2)
    return max(1, min(most, (MAX_MESSAGE_BYTES - _HEADROOM) // per_entry))


def _packed(f: Fields, name: str, dtype: np.dtype, length: int | None = None) -> np.ndarray:
    """A ``bin`` field as a 1-D array of ``dtype`` (of ``length`` items when given)."""
    value = f.data.get(name)
    if not isinstance(value, bytes):
        raise SchemaError(f"{f.where}: field {name!r} must be a msgpack bin of packed "
                          f"{dtype.str} values, got {type(value).__name__}")
    if len(value) % dtype.itemsize or (length is not None
                                       and len(value) != length * dtype.itemsize):
        wanted = f"{length} values" if length is not None else "whole values"
        raise SchemaError(f"{f.where}: field {name!r} holds {len(value)} bytes, not {wanted} "
                          f"of {dtype.itemsize} bytes")
    return np.frombuffer(value, dtype)


def _within(f: Fields, name: str, values: np.ndarray, lo: float, hi: float) -> None:
    # NaN fails both comparisons, so this also refuses non-finite numbers
    if values.size and not (np.all(values >= lo) and np.all(values <= hi)):
        raise SchemaError(f"{f.where}: every value of {name!r} must be finite and in "
                          f"[{lo:g}, {hi:g}]")


def _flat_indices(f: Fields, name: str, spec: SpaceSpec, length: int | None) -> np.ndarray:
    flat = _packed(f, name, _I8, length)
    if flat.size and not (np.all(flat >= 0) and np.all(flat < spec.capacity)):
        raise SchemaError(f"{f.where}: every flat index in {name!r} must be in "
                          f"0..{spec.capacity - 1} (the capacity of space {spec.name!r})")
    return flat


def _bin(array: np.ndarray, dtype: np.dtype) -> bytes:
    return np.ascontiguousarray(array, dtype).tobytes()


@dataclass(frozen=True, eq=False)
class FlatLookup:
    """Ask for the entries of keys given by flat index (query ``lookup``, memo protocol 1.1);
    the reply is :class:`EntryColumns`."""

    TYPE: ClassVar[str] = "memo_lookup"
    space: str
    """Space name (must match the key expression's)."""
    flat: np.ndarray
    """Flat indices of the keys wanted (``int64``, at most :func:`max_batch` of the space)."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"space": self.space, "memo_v": list(MEMO_VERSION),
                                "flat": _bin(self.flat, _I8)})

    @classmethod
    def decode(cls, payload: bytes, spec: SpaceSpec) -> FlatLookup:
        return cls.from_fields(unpack(payload, cls.TYPE), spec)

    @classmethod
    def from_fields(cls, f: Fields, spec: SpaceSpec) -> FlatLookup:
        f = Fields(f.data, cls.TYPE)  # name the message in every reason
        flat = _flat_indices(f, "flat", spec, None)
        if len(flat) > max_batch(spec):
            raise SchemaError(f"{f.where}: {len(flat)} keys in one look-up; space "
                              f"{spec.name!r} takes at most {max_batch(spec)}, split the batch")
        return cls(space=_space_name(f), flat=flat)

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, FlatLookup) and self.space == other.space
                and np.array_equal(self.flat, other.flat))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class EntryColumns:
    """Entries as columns: the reply to a memo protocol 1.1 ``lookup`` or ``scan``.

    Row ``i`` of every per-entry array belongs to the key of flat index ``flat[i]``. A
    look-up's rows are the keys found, in the order asked; a scan's are in key order.
    """

    TYPE: ClassVar[str] = "memo_columns"
    space: str
    """Space name."""
    flat: np.ndarray
    """Flat index of each entry's key (``int64``)."""
    points: np.ndarray
    """Mean image positions of the marks, px (``float64``, shape ``(entries, marks, 2)``)."""
    distance: np.ndarray
    """Mean end effector to target distance, px."""
    count: np.ndarray
    """Observations of each key (``int64``, >= 1)."""
    hits: np.ndarray
    """Observations that collided (0..count); the entry's ``hit`` is ``2 * hits >= count``."""
    sees: np.ndarray
    """Observations that saw the target (0..count); ``see`` is ``2 * sees > count``."""
    spread: np.ndarray
    """Root mean square distance of the observed marks from their mean, px."""
    first_robot: np.ndarray
    """Index into :attr:`robots` of the robot of the first observation."""
    first_time: np.ndarray
    """Time of the first observation, s since the Unix epoch."""
    last_robot: np.ndarray
    """Index into :attr:`robots` of the robot of the latest observation."""
    last_time: np.ndarray
    """Time of the latest observation, s since the Unix epoch."""
    robots: tuple[str, ...]
    """Names of the robots the rows refer to."""
    found: np.ndarray | None = None
    """Look-up: one flag per key asked, True where the row of that key is present (in order);
    scan: None."""
    next: int = -1
    """Scan: pass as ``after`` for the next page (-1: no more); look-up: -1."""

    def __len__(self) -> int:
        return len(self.flat)

    def entry(self, row: int, spec: SpaceSpec) -> Entry:
        """Row ``row`` as an :class:`Entry`."""
        # ndarray.item returns Python numbers, without numpy scalars in between
        count, hits, sees = self.count.item(row), self.hits.item(row), self.sees.item(row)
        return Entry(key=spec.key(self.flat.item(row)),
                     points=tuple((x, y) for x, y in self.points[row].tolist()),
                     hit=2 * hits >= count, see=2 * sees > count,
                     distance=self.distance.item(row), count=count, hits=hits, sees=sees,
                     spread=self.spread.item(row),
                     first_robot=self.robots[self.first_robot.item(row)],
                     first_time=self.first_time.item(row),
                     last_robot=self.robots[self.last_robot.item(row)],
                     last_time=self.last_time.item(row))

    def entries(self, spec: SpaceSpec) -> list[Entry | None]:
        """Look-up: one item per key asked (None where unknown); scan: every row."""
        rows = [self.entry(i, spec) for i in range(len(self))]
        if self.found is None:
            return list(rows)
        taken = iter(rows)
        return [next(taken) if present else None for present in self.found.tolist()]

    def check_answers(self, flat: np.ndarray) -> None:
        """Refuse a look-up reply that does not answer exactly the keys ``flat`` asked."""
        if (self.found is None or len(self.found) != len(flat)
                or not np.array_equal(self.flat, np.asarray(flat)[self.found])):
            raise SchemaError("memo_columns: the reply's keys are not the keys asked")

    def check_page(self, after: int) -> None:
        """Refuse a scan reply whose keys are not ascending above ``after``."""
        if self.found is not None or (len(self) and (
                self.flat[0] <= after or np.any(np.diff(self.flat) <= 0))):
            raise SchemaError(f"memo_columns: a scan page must hold keys ascending above "
                              f"{after}")

    def encode(self) -> bytes:
        body: dict[str, Any] = {
            "space": self.space, "memo_v": list(MEMO_VERSION), "entries": len(self),
            "next": self.next, "flat": _bin(self.flat, _I8), "points": _bin(self.points, _F8),
            "count": _bin(self.count, _I8), "hits": _bin(self.hits, _I8),
            "sees": _bin(self.sees, _I8), "first_robot": _bin(self.first_robot, _U4),
            "last_robot": _bin(self.last_robot, _U4), "robots": list(self.robots),
            **{name: _bin(getattr(self, name), _F8) for name in _FLOATS}}
        if self.found is not None:
            body["found"] = _bin(self.found, _U1)
        return pack(self.TYPE, body)

    @classmethod
    def decode(cls, payload: bytes, spec: SpaceSpec) -> EntryColumns:
        return cls.from_fields(unpack(payload, cls.TYPE), spec)

    @classmethod
    def from_fields(cls, f: Fields, spec: SpaceSpec) -> EntryColumns:
        f = Fields(f.data, cls.TYPE)  # name the message in every reason
        m = f.int("entries", lo=0, hi=max(MAX_KEYS, MAX_SCAN))
        count = _packed(f, "count", _I8, m)
        _within(f, "count", count, 1, 2**62)
        counted = {name: _packed(f, name, _I8, m) for name in ("hits", "sees")}
        for name, values in counted.items():
            if m and not (np.all(values >= 0) and np.all(values <= count)):
                raise SchemaError(f"{f.where}: every value of {name!r} must be in 0..count")
        points = _packed(f, "points", _F8, m * spec.marks * 2)
        _within(f, "points", points, -MAX_COORD, MAX_COORD)
        floats = {name: _packed(f, name, _F8, m) for name in _FLOATS}
        for name, values in floats.items():
            _within(f, name, values, 0.0, _FLOATS[name])
        robots = tuple(f.list("robots", max_len=2 * m))
        if not all(isinstance(r, str) and len(r) <= _ROBOT_NAME for r in robots):
            raise SchemaError(f"{f.where}: 'robots' must hold names of at most {_ROBOT_NAME} "
                              "characters")
        refs = {name: _packed(f, name, _U4, m) for name in ("first_robot", "last_robot")}
        for name, values in refs.items():
            if m and int(values.max()) >= len(robots):
                raise SchemaError(f"{f.where}: {name!r} refers past the {len(robots)} robots")
        return cls(space=_space_name(f), flat=_flat_indices(f, "flat", spec, m),
                   points=points.reshape(m, spec.marks, 2), count=count, **counted, **floats,
                   **refs, robots=robots, found=_found(f, m),
                   next=f.int("next", lo=-1, hi=2**62, default=-1))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EntryColumns):
            return False
        for field in fields(self):
            mine, theirs = getattr(self, field.name), getattr(other, field.name)
            if isinstance(mine, np.ndarray) or isinstance(theirs, np.ndarray):
                if mine is None or theirs is None or not np.array_equal(mine, theirs):
                    return False
            elif mine != theirs:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]


def _found(f: Fields, m: int) -> np.ndarray | None:
    if "found" not in f.data:
        return None
    flags = _packed(f, "found", _U1)
    if len(flags) > MAX_KEYS or np.any(flags > 1) or int(flags.sum()) != m:
        raise SchemaError(f"{f.where}: 'found' must hold at most {MAX_KEYS} flags 0 or 1, "
                          f"{m} of them 1 (one per entry)")
    return flags.view(np.bool_)


def decode_lookup(payload: bytes, spec: SpaceSpec) -> Lookup | FlatLookup:
    """A ``memo_lookup`` of either memo protocol version: :class:`FlatLookup` when it asks
    for memo protocol 1.1 or later, else :class:`Lookup` (1.0)."""
    f = unpack(payload, Lookup.TYPE)
    if memo_minor(f) >= 1:
        return FlatLookup.from_fields(f, spec)
    return Lookup.from_fields(f, spec)


def decode_entries_reply(payload: bytes, spec: SpaceSpec) -> Entries | EntryColumns:
    """A ``lookup`` or ``scan`` reply of either memo protocol version (a store of memo
    protocol 1.0 answers with :class:`Entries` whatever was asked)."""
    f = unpack(payload, (EntryColumns.TYPE, Entries.TYPE))
    if f.data["type"] == EntryColumns.TYPE:
        return EntryColumns.from_fields(f, spec)
    return Entries.from_fields(f, spec)
