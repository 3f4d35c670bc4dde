"""The memo's embedded database: SQLite in WAL mode, every observation kept with provenance.

Durability: the database runs in WAL mode with ``synchronous=FULL``. A commit appends the
transaction to the write-ahead log and fsyncs the log before it returns, and the service
replies to an observe request only after its commit returned; so every acknowledged
observation survives a kill -9 of the store and also an operating-system crash or power loss.
(``NORMAL`` would survive the kill -9 too, the log being in the page cache, but could lose the
latest commits on power loss; one fsync per observe batch is cheap next to the robot second
each observation cost.)

Tables: ``spaces`` (spec and sizes), ``observations`` (one row per observation id: effect,
robot, simulated or physical, time), ``entries`` (per key: running mean of the marks and the
distance, sum of squared deviations for the spread, counts, first and last robot and time),
``counters`` (per space, what clients reported), ``reporters`` (the last report sequence
number applied per client, so that a report is counted once), ``disagreements`` (observations
that contradicted their key's entry: another hit flag, or a mark farther than the space's
tolerance from the mean; each is still stored and folded into the entry, never silently),
``robots`` (which robot may write to which space, with who registered it and when; kept by
:class:`memo_store._registry.RobotRegistry`, :attr:`MemoStorage.registry`).
"""

from __future__ import annotations

import json
import logging
import math
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from ._columns import EntryColumns
from ._counters import COUNTS, Counters
from ._errors import MemoRequestError, StorageError
from ._index import SpaceIndex
from ._messages import Entry, Observation, SpaceInfo
from ._registry import RobotRegistry
from ._space import SpaceSpec

__all__ = ["SCHEMA_VERSION", "MemoStorage", "SpaceTotals"]

SCHEMA_VERSION = 1
"""``PRAGMA user_version`` of databases this version writes."""
log = logging.getLogger("memo_store")
_COUNTER_COLUMNS = [f.name for f in fields(Counters)]
_COUNTER_DDL = ", ".join(f"{c} {'INTEGER' if c in COUNTS else 'REAL'} NOT NULL DEFAULT 0"
                         for c in _COUNTER_COLUMNS)

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS spaces (
    name TEXT PRIMARY KEY, spec TEXT NOT NULL, created REAL NOT NULL,
    entries INTEGER NOT NULL DEFAULT 0, observations INTEGER NOT NULL DEFAULT 0);
CREATE TABLE IF NOT EXISTS observations (
    obs_id TEXT PRIMARY KEY, space TEXT NOT NULL, key INTEGER NOT NULL, points TEXT NOT NULL,
    hit INTEGER NOT NULL, see INTEGER NOT NULL, distance REAL NOT NULL, robot TEXT NOT NULL,
    physical INTEGER NOT NULL, time REAL NOT NULL, stored REAL NOT NULL);
CREATE INDEX IF NOT EXISTS observations_by_key ON observations (space, key);
CREATE TABLE IF NOT EXISTS entries (
    space TEXT NOT NULL, key INTEGER NOT NULL, points TEXT NOT NULL, m2 REAL NOT NULL,
    distance REAL NOT NULL, count INTEGER NOT NULL, hits INTEGER NOT NULL,
    sees INTEGER NOT NULL, first_robot TEXT NOT NULL, first_time REAL NOT NULL,
    last_robot TEXT NOT NULL, last_time REAL NOT NULL,
    PRIMARY KEY (space, key)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS counters (
    space TEXT PRIMARY KEY, {_COUNTER_DDL});
CREATE TABLE IF NOT EXISTS reporters (
    space TEXT NOT NULL, client TEXT NOT NULL, last_seq INTEGER NOT NULL,
    PRIMARY KEY (space, client)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS disagreements (
    obs_id TEXT PRIMARY KEY, space TEXT NOT NULL, key INTEGER NOT NULL, kind TEXT NOT NULL,
    offset REAL NOT NULL, entry_hit INTEGER NOT NULL, observed_hit INTEGER NOT NULL,
    entry_count INTEGER NOT NULL, robot TEXT NOT NULL, time REAL NOT NULL);
CREATE INDEX IF NOT EXISTS disagreements_by_space ON disagreements (space, key);
"""


@dataclass(frozen=True)
class SpaceTotals:
    """One space's sizes and reported counters, as stored."""

    spec: SpaceSpec
    """The space."""
    entries: int
    """Distinct keys observed."""
    observations: int
    """Observations stored."""
    counters: Counters
    """Sum of all clients' reports."""
    disagreements: int = 0
    """Observations that contradicted what the memo held for their key."""


class MemoStorage:
    """The database behind one memo store; safe to share between threads."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, isolation_level=None,
                                       check_same_thread=False, timeout=10.0)
            self._prepare()
            self.registry = RobotRegistry(self._db, self._lock)
            """The robots registered per space (read at every observe request)."""
        except sqlite3.Error as exc:
            raise StorageError(f"cannot open the memo database {self.path}: {exc}; is it a "
                               "memo database, and not in use by another store?") from exc
        except OSError as exc:
            raise StorageError(f"cannot create {self.path.parent}: {exc.strerror}") from exc
        self._specs = {s.name: s for s in self._load_specs()}
        self._indexes: dict[str, SpaceIndex] = {}
        """Per space, the committed entries in memory (built at first use, see _index)."""

    def _prepare(self) -> None:
        db = self._db
        version = db.execute("PRAGMA user_version").fetchone()[0]
        has_tables = db.execute("SELECT count(*) FROM sqlite_master").fetchone()[0] > 0
        if has_tables and version != SCHEMA_VERSION:
            raise StorageError(f"{self.path} has memo schema version {version}, this version "
                               f"reads {SCHEMA_VERSION}; use another --db path")
        mode = db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if mode.lower() != "wal":
            raise StorageError(f"{self.path}: cannot switch to WAL mode (got {mode!r}); put the "
                               "database on a local file system")
        db.execute("PRAGMA synchronous=FULL")
        db.executescript(_SCHEMA)
        db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    def _load_specs(self) -> list[SpaceSpec]:
        rows = self._db.execute("SELECT spec FROM spaces").fetchall()
        return [SpaceSpec.from_wire(json.loads(row[0]), "stored space") for row in rows]

    def close(self) -> None:
        with self._lock:
            self._db.close()

    # spaces -------------------------------------------------------------------------------

    def spec(self, name: str) -> SpaceSpec:
        """The spec of a declared space; an unknown one is a request error."""
        spec = self._specs.get(name)
        if spec is None:
            raise MemoRequestError("unknown_space", f"no space {name!r} in this store; declare "
                                   "it first with an 'open' query")
        return spec

    def spaces(self) -> list[SpaceSpec]:
        return list(self._specs.values())

    def open_space(self, spec: SpaceSpec) -> SpaceInfo:
        """Declare ``spec``, or check it equals the stored space of that name."""
        with self._lock:
            known = self._specs.get(spec.name)
            if known is not None and known != spec:
                raise MemoRequestError("conflict", f"space {spec.name!r} exists with another "
                                       f"spec {known.to_wire()}; robots whose observations "
                                       "differ need their own space name")
            if known is None:
                with self._transaction():
                    self._db.execute("INSERT INTO spaces (name, spec, created) VALUES (?, ?, ?)",
                                     (spec.name, json.dumps(spec.to_wire()), time.time()))
                    self._db.execute("INSERT INTO counters (space) VALUES (?)", (spec.name,))
                self._specs[spec.name] = spec
            row = self._db.execute("SELECT entries, observations, created FROM spaces "
                                   "WHERE name = ?", (spec.name,)).fetchone()
        self._index(spec.name)
        return SpaceInfo(spec=spec, entries=row[0], observations=row[1], created=row[2])

    # reads --------------------------------------------------------------------------------

    def lookup(self, space: str, keys: tuple[tuple[int, ...], ...]) -> list[Entry | None]:
        """The entries of ``keys``, in order (None where the space holds none)."""
        spec = self.spec(space)
        flat = np.fromiter((spec.index(k) for k in keys), np.int64, len(keys))
        return self.lookup_columns(space, flat).entries(spec)

    def lookup_columns(self, space: str, flat: np.ndarray) -> EntryColumns:
        """The entries of the keys of flat indices ``flat`` as columns, from memory."""
        return self._index(space).lookup(flat)

    def scan(self, space: str, after: int, limit: int) -> tuple[list[Entry], int]:
        """Entries with a flat key above ``after``, in key order; and the next ``after``."""
        page = self.scan_columns(space, after, limit)
        return page.entries(self.spec(space)), page.next  # type: ignore[return-value]

    def scan_columns(self, space: str, after: int, limit: int) -> EntryColumns:
        """:meth:`scan` as columns, from memory."""
        return self._index(space).scan(after, limit)

    def index_bytes(self, space: str) -> int:
        """Bytes the in-memory index of ``space`` holds."""
        return self._index(space).nbytes()

    def _index(self, space: str) -> SpaceIndex:
        """The space's index, read from the committed rows the first time it is wanted."""
        index = self._indexes.get(space)
        if index is not None:
            return index
        spec = self.spec(space)
        # under the lock no observe transaction commits between the read and the moment the
        # index is registered to receive the commits that follow
        with self._lock:
            index = self._indexes.get(space)
            if index is None:
                index = SpaceIndex(spec)
                index.load(self._db.execute(
                    "SELECT key, points, m2, distance, count, hits, sees, first_robot, "
                    "first_time, last_robot, last_time FROM entries WHERE space = ? "
                    "ORDER BY key", (space,)))
                self._indexes[space] = index
        return index

    def _index_committed(self, space: str, entries: list[Entry]) -> None:
        """Bring the space's index in step with a transaction that has just committed."""
        index = self._indexes.get(space)
        if index is None:
            return  # built from the database when first wanted, commit included
        try:
            index.apply(entries)
        except Exception:  # the database has the rows: rebuild from it rather than serve stale
            log.exception("memo index of space %s out of step; rebuilding it", space)
            del self._indexes[space]

    def totals(self, space: str = "") -> list[SpaceTotals]:
        names = [space] if space else sorted(self._specs)
        out = []
        with self._lock:
            for name in names:
                spec = self.spec(name)
                entries, observations = self._db.execute(
                    "SELECT entries, observations FROM spaces WHERE name = ?", (name,)).fetchone()
                row = self._db.execute(f"SELECT {', '.join(_COUNTER_COLUMNS)} FROM counters "
                                       "WHERE space = ?", (name,)).fetchone()
                disagreements = self._db.execute("SELECT count(*) FROM disagreements WHERE "
                                                 "space = ?", (name,)).fetchone()[0]
                out.append(SpaceTotals(spec=spec, entries=entries, observations=observations,
                                       counters=_counters(row), disagreements=disagreements))
        return out

    # writes -------------------------------------------------------------------------------

    def observe(self, space: str, observations: tuple[Observation, ...]
                ) -> tuple[list[tuple[Observation, Entry]], list[str]]:
        """Store new observations in one transaction: (accepted with their entries, duplicates).

        The caller has validated every observation against the space; when this returns,
        the accepted ones are durable.
        """
        spec = self.spec(space)
        accepted: list[tuple[Observation, Entry]] = []
        duplicate: list[str] = []
        now = time.time()
        committed = lambda: self._index_committed(space, [e for _, e in accepted])  # noqa: E731
        with self._lock, self._transaction(on_commit=committed):
            new_keys = 0
            for obs in observations:
                cursor = self._db.execute(
                    "INSERT OR IGNORE INTO observations VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (obs.obs_id, space, spec.index(obs.key), json.dumps(obs.points),
                     int(obs.hit), int(obs.see), obs.distance, obs.robot, int(obs.physical),
                     obs.time, now))
                if cursor.rowcount == 0:
                    duplicate.append(obs.obs_id)
                    continue
                entry, is_new = self._merge(spec, obs)
                new_keys += is_new
                accepted.append((obs, entry))
            self._db.execute("UPDATE spaces SET entries = entries + ?, observations = "
                             "observations + ? WHERE name = ?", (new_keys, len(accepted), space))
        return accepted, duplicate

    def _merge(self, spec: SpaceSpec, obs: Observation) -> tuple[Entry, bool]:
        """Fold one observation into its key's entry (Welford's running mean and M2), after
        recording it as a disagreement if it contradicts the entry."""
        index = spec.index(obs.key)
        row = self._db.execute("SELECT * FROM entries WHERE space = ? AND key = ?",
                               (spec.name, index)).fetchone()
        if row is not None:
            self._check_agreement(spec, obs, _entry(spec, row))
        if row is None:
            values = (spec.name, index, json.dumps(obs.points), 0.0, obs.distance, 1,
                      int(obs.hit), int(obs.see), obs.robot, obs.time, obs.robot, obs.time)
            self._db.execute("INSERT INTO entries VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                             values)
            return _entry(spec, values), True
        count = row[5] + 1
        mean = [c for pair in json.loads(row[2]) for c in pair]
        sample = [c for pair in obs.points for c in pair]
        m2 = row[3]
        for i, x in enumerate(sample):
            delta = x - mean[i]
            mean[i] += delta / count
            m2 += delta * (x - mean[i])
        distance = row[4] + (obs.distance - row[4]) / count
        points = [[mean[i], mean[i + 1]] for i in range(0, len(mean), 2)]
        first = (row[8], row[9])
        last = (obs.robot, obs.time) if obs.time >= row[11] else (row[10], row[11])
        values = (spec.name, index, json.dumps(points), m2, distance, count,
                  row[6] + int(obs.hit), row[7] + int(obs.see), *first, *last)
        self._db.execute("UPDATE entries SET points = ?, m2 = ?, distance = ?, count = ?, "
                         "hits = ?, sees = ?, last_robot = ?, last_time = ? WHERE space = ? "
                         "AND key = ?", (*values[2:8], *last, spec.name, index))
        return _entry(spec, values), False

    def _check_agreement(self, spec: SpaceSpec, obs: Observation, entry: Entry) -> None:
        offset = max(math.dist(seen, mean) for seen, mean in zip(obs.points, entry.points,
                                                                strict=True))
        kinds = [kind for kind, differs in (("hit", obs.hit != entry.hit),
                                            ("marks", offset > spec.tolerance)) if differs]
        if not kinds:
            return
        log.warning("space %s key %s: observation %s of robot %s disagrees with the memo (%s; "
                    "marks up to %.1f px off the mean of %d, tolerance %.1f px)", spec.name,
                    list(obs.key), obs.obs_id, obs.robot, " and ".join(kinds), offset,
                    entry.count, spec.tolerance)
        self._db.execute("INSERT OR IGNORE INTO disagreements VALUES (?, ?, ?, ?, ?, ?, ?, ?, "
                         "?, ?)", (obs.obs_id, spec.name, spec.index(obs.key), "+".join(kinds),
                                   offset, int(entry.hit), int(obs.hit), entry.count,
                                   obs.robot, obs.time))

    def disagreements_of(self, space: str) -> list[dict[str, Any]]:
        """Every recorded disagreement of a space, oldest first: ``obs_id``, ``key`` (the
        configuration), ``kind`` (``hit``, ``marks`` or ``hit+marks``), ``offset`` (farthest
        mark from the entry's mean, px), ``entry_hit``, ``observed_hit``, ``entry_count``
        (observations of the key before this one), ``robot``, ``time``."""
        spec = self.spec(space)
        with self._lock:
            cursor = self._db.execute("SELECT * FROM disagreements WHERE space = ? ORDER BY "
                                      "time, obs_id", (space,))
            names = [d[0] for d in cursor.description]
            rows = [dict(zip(names, row, strict=True)) for row in cursor.fetchall()]
        for row in rows:
            row["key"] = spec.key(row["key"])
            row["entry_hit"], row["observed_hit"] = bool(row["entry_hit"]), bool(
                row["observed_hit"])
            del row["space"]
        return rows

    def report(self, space: str, client: str, seq: int, counters: Counters) -> bool:
        """Add a client's increments once per sequence number; True when seen before."""
        self.spec(space)
        with self._lock, self._transaction():
            row = self._db.execute("SELECT last_seq FROM reporters WHERE space = ? AND "
                                   "client = ?", (space, client)).fetchone()
            if row is not None and seq <= row[0]:
                return True
            self._db.execute("INSERT OR REPLACE INTO reporters VALUES (?, ?, ?)",
                             (space, client, seq))
            assignments = ", ".join(f"{c} = {c} + ?" for c in _COUNTER_COLUMNS)
            self._db.execute(f"UPDATE counters SET {assignments} WHERE space = ?",
                             (*(getattr(counters, c) for c in _COUNTER_COLUMNS), space))
        return False

    def observations_of(self, space: str, key: tuple[int, ...]) -> list[dict[str, Any]]:
        """Every stored observation of one key, oldest first (for inspection and tests)."""
        spec = self.spec(space)
        with self._lock:
            cursor = self._db.execute("SELECT * FROM observations WHERE space = ? AND key = ? "
                                      "ORDER BY time", (space, spec.index(key)))
            names = [d[0] for d in cursor.description]
            return [dict(zip(names, row, strict=True)) for row in cursor.fetchall()]

    def _transaction(self, on_commit: Callable[[], None] | None = None) -> _Transaction:
        return _Transaction(self._db, on_commit)


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (or ``ROLLBACK`` on an exception); ``on_commit``
    runs once the COMMIT returned (never after a rollback)."""

    def __init__(self, db: sqlite3.Connection, on_commit: Callable[[], None] | None) -> None:
        self._db = db
        self._on_commit = on_commit

    def __enter__(self) -> None:
        self._db.execute("BEGIN IMMEDIATE")

    def __exit__(self, kind: object, *_: object) -> None:
        self._db.execute("ROLLBACK" if kind is not None else "COMMIT")
        if kind is None and self._on_commit is not None:
            self._on_commit()


def _entry(spec: SpaceSpec, row: tuple[Any, ...]) -> Entry:
    (_, index, points, m2, distance, count, hits, sees, first_robot, first_time,
     last_robot, last_time) = row
    pairs = tuple((float(x), float(y)) for x, y in json.loads(points))
    return Entry(key=spec.key(index), points=pairs, hit=2 * hits >= count, see=2 * sees > count,
                 distance=distance, count=count, hits=hits, sees=sees,
                 spread=math.sqrt(max(m2, 0.0) / (count * spec.marks)),
                 first_robot=first_robot, first_time=first_time, last_robot=last_robot,
                 last_time=last_time)


def _counters(row: tuple[Any, ...]) -> Counters:
    values: dict[str, Any] = {name: int(v) if name in COUNTS else float(v)
                              for name, v in zip(_COUNTER_COLUMNS, row, strict=True)}
    return Counters(**values)
