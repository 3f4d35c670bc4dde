"""The worker-side memo client: a local cache that reads through to the store in batches.

One client serves one worker in one space (it is not thread-safe). It

* keeps every entry it has seen in a local cache, filled at start by scanning the space, kept
  current by the space's new-observation events, and read through to the store on a local miss
  (the wanted key and its uncached grid neighbours in one batch); scans and look-ups use the
  columnar replies of memo protocol 1.1 (entry maps with a 1.0 store), whose rows stay in
  their arrays until a key is first read;
* records the robot's observations: each goes to the journal (fsynced), into the cache, and to
  the store as an acknowledged query; unacknowledged ones are sent again later (after a store
  restart, or by a client opened on the same journal after a worker restart), and the store
  keeps each observation id once; each robot's observations go to its own key
  (``<p>/memo/<space>/observe/<robot>``), and those of a robot the store does not take yet
  (not registered for the space) stay pending too;
* accumulates counters and reports them as sealed, journaled, numbered increments, so that the
  store counts each exactly once (counts made while a sealed report still waits for its
  acknowledgement are merged into the next report; they are not journaled before that).

When no store answers, the client keeps working from its cache and journal and tries again
after ``retry_s``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import logging
import time
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from schemas import Keys, SchemaError, TransportError

from ._columns import EntryColumns, FlatLookup, decode_entries_reply, max_batch
from ._counters import Counters
from ._errors import MemoError, MemoRequestError, StoreUnavailableError
from ._journal import Journal
from ._messages import (
    MAX_KEYS,
    MAX_OBSERVATIONS,
    Entries,
    Entry,
    Lookup,
    MemoEvent,
    Observation,
    Observe,
    ObserveAck,
    OpenSpace,
    Report,
    ReportAck,
    Scan,
    SpaceInfo,
)
from ._query import request
from ._space import SpaceSpec

__all__ = ["MAX_GRID", "MemoClient"]

MAX_GRID = 2**24
"""Largest space whose known-free grid the client keeps as an array (for the roadmap)."""
_EVENTS = 16384
log = logging.getLogger("memo_store")


class MemoClient:
    """A worker's view of one memo space.

    ``journal``: file of unacknowledged observations and reports (None: kept in memory only);
    ``timeout_s``: timeout of one query, s; ``retry_s``: pause before asking a store that did
    not answer again, s; ``preload``: read the whole space at start; ``prefetch``: a local miss
    also asks for the key's uncached grid neighbours; ``fsync``: fsync each journal record.
    """

    def __init__(self, session: Any, spec: SpaceSpec, *, keys: Keys | None = None,
                 journal: str | Path | None = None, timeout_s: float = 5.0,
                 retry_s: float = 2.0, preload: bool = True, prefetch: bool = True,
                 fsync: bool = True) -> None:
        self.session = session
        self.spec = spec
        self.keys = keys or Keys()
        self.timeout_s = timeout_s
        self.retry_s = retry_s
        self.preload = preload
        self.prefetch = prefetch
        self.journal = Journal(journal, spec.name, fsync=fsync) if journal else None
        self.client_id = self.journal.client if self.journal else f"c-{uuid.uuid4().hex[:16]}"
        self.events_applied = 0
        """Entries taken from new-observation events."""
        self.store_lookups = 0
        """Look-up queries sent to the store (local misses)."""
        self._cache: dict[int, Entry | tuple[EntryColumns, int]] = {}
        self._columnar = True
        """Look up with memo protocol 1.1 (False once a 1.0 store refused it)."""
        self._radix = spec.positions ** np.arange(spec.dof - 1, -1, -1, dtype=np.int64)
        self._free = np.zeros(spec.capacity, dtype=bool) if spec.capacity <= MAX_GRID else None
        self._pending: dict[str, Observation] = {}
        self._reports: dict[int, Counters] = {}
        self._unsent = Counters()
        self._seq = 0
        self._opened = False
        self._retry_at = 0.0
        self._neighbours = [d for d in itertools.product((-1, 0, 1), repeat=spec.dof) if any(d)]
        self._restore_journal()
        try:
            self._subscriber = session.declare_subscriber(
                self.keys.memo(spec.name, "events"), zenoh.handlers.RingChannel(_EVENTS))
        except zenoh.ZError as exc:
            if self.journal is not None:
                self.journal.close()
            raise TransportError(f"cannot subscribe to {self.keys.memo(spec.name, 'events')}: "
                                 f"{exc}") from exc
        try:
            self._contact()
        except BaseException:
            self._release()
            raise

    # connection and replay ----------------------------------------------------------------

    def _restore_journal(self) -> None:
        if self.journal is None:
            return
        for obs_id, wire in self.journal.observations.items():
            try:
                obs = Observation.from_wire(wire, self.spec, f"journal {obs_id}")
            except SchemaError as exc:
                log.warning("journal %s: dropping %s", self.journal.path, exc.reason)
                continue
            self._pending[obs_id] = obs
            self._remember(Entry.of(obs), provisional=True)
        for seq, wire in self.journal.reports.items():
            self._reports[seq] = Counters.from_wire(wire, f"journal report {seq}")
        self._seq = self.journal.seq

    def _contact(self) -> bool:
        """Open the space, preload, and send everything pending; False if no store answered."""
        if time.monotonic() < self._retry_at:
            return False
        try:
            if not self._opened:
                self._open()
            self._send_pending()
            self._send_reports()
        except StoreUnavailableError as exc:
            self._retry_at = time.monotonic() + self.retry_s
            log.info("%s; working from the local cache and journal", exc)
            return False
        return True

    def _open(self) -> SpaceInfo:
        reply = self._request("open", OpenSpace(self.spec).encode())
        info = SpaceInfo.decode(reply)
        self._opened = True
        if self.preload:
            self.refresh()
        return info

    def _request(self, verb: str, payload: bytes, robot: str | None = None) -> bytes:
        key = (self.keys.memo_observe(self.spec.name, robot) if robot is not None
               else self.keys.memo(self.spec.name, verb))
        try:
            return request(self.session, key, payload, self.timeout_s)
        except MemoRequestError as exc:
            if exc.code != "unknown_space" or verb == "open":
                raise
        # the store lost the space (a new database): declare it again, once
        self._opened = False
        self._open()
        return request(self.session, key, payload, self.timeout_s)

    def _observe(self, robot: str, batch: list[Observation]) -> ObserveAck:
        """Send one robot's observations on its own observe key (the one the ACL grants it)."""
        message = Observe(self.spec.name, tuple(batch))
        return ObserveAck.decode(self._request("observe", message.encode(), robot))

    def refresh(self) -> int:
        """Read every entry of the space from the store into the cache; returns how many."""
        after, count = -1, 0
        while True:
            scan = Scan(self.spec.name, after, columnar=True)
            reply = decode_entries_reply(self._request("scan", scan.encode()), self.spec)
            if isinstance(reply, EntryColumns):
                reply.check_page(after)
                self._remember_columns(reply)
                count += len(reply)
            else:  # a store of memo protocol 1.0
                for entry in reply.entries:
                    if entry is not None:
                        self._remember(entry)
                        count += 1
            if reply.next < 0:
                return count
            after = reply.next

    # the cache ----------------------------------------------------------------------------
    # Each value is an Entry, or (columns, row) for an entry received in a columnar reply and
    # not asked for since: it becomes an Entry when first read, so a batch costs one dict
    # update and no object per entry.

    def _remember(self, entry: Entry, provisional: bool = False) -> None:
        index = self.spec.index(entry.key)
        if index in self._cache and (provisional or self._count_at(index) > entry.count):
            return
        self._cache[index] = entry
        if self._free is not None:
            self._free[index] = not entry.hit

    def _remember_columns(self, columns: EntryColumns) -> None:
        cache = self._cache
        flat = columns.flat.tolist()
        rows: Sequence[int] = range(len(flat))
        if any(index in cache for index in flat):
            counts = columns.count.tolist()
            rows = [row for row, index in enumerate(flat)
                    if index not in cache or self._count_at(index) <= counts[row]]
        cache.update((flat[row], (columns, row)) for row in rows)
        if self._free is not None and len(rows):
            taken = np.asarray(rows, np.int64)
            self._free[columns.flat[taken]] = 2 * columns.hits[taken] < columns.count[taken]

    def _count_at(self, index: int) -> int:
        value = self._cache[index]
        if isinstance(value, Entry):
            return value.count
        return int(value[0].count[value[1]])

    def _entry_at(self, index: int) -> Entry | None:
        value = self._cache.get(index)
        if value is None or isinstance(value, Entry):
            return value
        entry = self._cache[index] = value[0].entry(value[1], self.spec)
        return entry

    def _drain_events(self) -> None:
        while True:
            try:
                sample = self._subscriber.try_recv()
            except zenoh.ZError:
                return
            if sample is None:
                return
            try:
                event = MemoEvent.decode(bytes(sample.payload.to_bytes()), self.spec)
            except SchemaError as exc:
                log.warning("ignoring a bad memo event: %s", exc.reason)
                continue
            self._remember(event.entry)
            self.events_applied += 1

    def peek(self, key: Sequence[int]) -> Entry | None:
        """The cached entry of ``key`` (after applying the events received), no store query."""
        self._drain_events()
        return self._entry_at(self.spec.index(key))

    def get(self, key: Sequence[int]) -> Entry | None:
        """The entry of ``key``: from the cache, else read through to the store (None: unknown
        to the memo, or no store answering)."""
        entry = self.peek(key)
        if entry is not None:
            return entry
        wanted = [tuple(key)]
        if self.prefetch:
            wanted += [k for k in self._around(key) if self.spec.index(k) not in self._cache]
        try:
            self.fetch(wanted)
        except StoreUnavailableError:
            self._retry_at = time.monotonic() + self.retry_s
            return None
        except MemoRequestError as exc:
            if exc.code != "internal":
                raise
            log.warning("memo look-up failed, counting a miss: %s", exc.reason)
            return None
        return self._entry_at(self.spec.index(key))

    def lookup(self, keys: Sequence[Sequence[int]] | np.ndarray) -> list[Entry | None]:
        """Ask the store for ``keys`` (in as few batches as the space allows), cache what it
        knows, and return its entries in the order asked (None where it knows none)."""
        out: list[Entry | None] = []
        for reply in self._read_through(keys):
            out += reply.entries(self.spec) if isinstance(reply, EntryColumns) else reply
        return out

    def fetch(self, keys: Sequence[Sequence[int]] | np.ndarray) -> np.ndarray:
        """:meth:`lookup` without building entries: returns, per key, whether the store knew
        it (its entry is then in the cache, for :meth:`peek`). ``keys`` may be an integer
        array of shape ``(n, dof)``."""
        found = [_found(reply) for reply in self._read_through(keys)]
        return np.concatenate(found) if found else np.zeros(0, bool)

    def _read_through(self, keys: Sequence[Sequence[int]] | np.ndarray
                      ) -> list[EntryColumns | list[Entry | None]]:
        if time.monotonic() < self._retry_at:
            raise StoreUnavailableError("the memo store did not answer recently; retrying "
                                        f"after {self.retry_s:g} s")
        if not self._opened:
            self._open()
        flat = self._flat(keys)
        step = max_batch(self.spec) if self._columnar else MAX_KEYS
        return [self._lookup_batch(flat[start:start + step])
                for start in range(0, len(flat), step)]

    def _flat(self, keys: Sequence[Sequence[int]] | np.ndarray) -> np.ndarray:
        """Flat indices of ``keys``; a key off the grid is refused here, as the store would."""
        grid = np.asarray(keys, np.int64).reshape(-1, self.spec.dof) if len(keys) else (
            np.zeros((0, self.spec.dof), np.int64))
        if grid.size and (grid.min() < 0 or grid.max() >= self.spec.positions):
            bad = grid[np.any((grid < 0) | (grid >= self.spec.positions), axis=1)][0]
            raise MemoError(f"key {bad.tolist()} is off the grid of space {self.spec.name!r}: "
                            f"each value must be in 0..{self.spec.positions - 1}")
        return grid @ self._radix

    def _lookup_batch(self, flat: np.ndarray) -> EntryColumns | list[Entry | None]:
        """One look-up query; caches what the store knows."""
        self.store_lookups += 1
        if self._columnar:
            try:
                payload = self._request("lookup", FlatLookup(self.spec.name, flat).encode())
            except MemoRequestError as exc:
                if exc.code != "bad_request":
                    raise
                entries = self._lookup_maps(flat)  # raises again if not a 1.0 store's refusal
                log.info("the memo store speaks memo protocol 1.0; looking up with entry maps")
                self._columnar = False
                return entries
            reply = decode_entries_reply(payload, self.spec)
            if isinstance(reply, EntryColumns):
                reply.check_answers(flat)
                self._remember_columns(reply)
                return reply
            entries = list(reply.entries)
        else:
            entries = self._lookup_maps(flat)
        for entry in entries:
            if entry is not None:
                self._remember(entry)
        return entries

    def _lookup_maps(self, flat: np.ndarray) -> list[Entry | None]:
        message = Lookup(self.spec.name, tuple(self.spec.key(i) for i in flat.tolist()))
        reply = Entries.decode(self._request("lookup", message.encode()), self.spec)
        if len(reply.entries) != len(flat):
            raise SchemaError("memo_entries: the reply does not hold one item per key asked")
        return list(reply.entries)

    def _around(self, key: Sequence[int]) -> Iterable[tuple[int, ...]]:
        top = self.spec.positions
        for delta in self._neighbours:
            near = tuple(k + d for k, d in zip(key, delta, strict=True))
            if all(0 <= v < top for v in near):
                yield near

    @property
    def entries(self) -> int:
        """Entries in the local cache."""
        return len(self._cache)

    def cached(self) -> list[Entry]:
        """Every cached entry."""
        self._drain_events()
        return [entry for index in list(self._cache)
                if (entry := self._entry_at(index)) is not None]

    def free_grid(self) -> np.ndarray:
        """Boolean array of shape ``(positions,) * dof``: True where the memo knows the
        configuration is free (a live view, updated as entries arrive)."""
        if self._free is None:
            raise MemoError(f"space {self.spec.name!r} has {self.spec.capacity} keys, too many "
                            f"for a roadmap grid (at most {MAX_GRID})")
        self._drain_events()
        return self._free.reshape((self.spec.positions,) * self.spec.dof)

    # observations -------------------------------------------------------------------------

    def record(self, obs: Observation) -> None:
        """Journal ``obs``, cache it, and send it to the store (kept pending if none answers)."""
        self.record_many((obs,))

    def record_many(self, observations: Iterable[Observation]) -> None:
        """:meth:`record` for several observations, sent to the store together (one query per
        ``MAX_OBSERVATIONS``)."""
        for obs in observations:
            self._take(obs)
        self._contact()

    def _take(self, obs: Observation) -> None:
        """Check, journal and cache ``obs``, pending for the store."""
        if obs.physical != self.spec.physical:
            kind = "physical" if self.spec.physical else "simulated"
            raise MemoError(f"space {self.spec.name!r} holds only {kind} observations; robot "
                            f"{obs.robot} belongs in a space of its own kind")
        try:  # what the store would refuse is never journaled or cached
            Observation.from_wire(obs.to_wire(), self.spec, f"observation {obs.obs_id}")
        except SchemaError as exc:
            raise MemoError(f"robot {obs.robot} made an invalid observation, not recorded: "
                            f"{exc.reason}") from exc
        if self.journal is not None:
            self.journal.add_observation(obs.to_wire())
        self._pending[obs.obs_id] = obs
        known = self._entry_at(self.spec.index(obs.key))
        if known is not None and known.hit != obs.hit:
            self._fold_flag(known, obs)
        else:
            self._remember(Entry.of(obs), provisional=True)

    def _fold_flag(self, known: Entry, obs: Observation) -> None:
        """Count an observation that contradicts the cached hit flag as the store will (a tie
        is a collision), so that a robot that collided where the memo said free keeps its
        sync paths off that configuration at once, and an event older than the observation
        cannot undo that."""
        hits, count = known.hits + int(obs.hit), known.count + 1
        self._remember(dataclasses.replace(known, hits=hits, count=count,
                                           hit=2 * hits >= count))

    def new_observation(self, key: Sequence[int], points: Sequence[Sequence[float]], hit: bool,
                        see: bool, distance: float, robot: str, physical: bool) -> Observation:
        """An :class:`Observation` with a fresh id, stamped now."""
        return Observation(obs_id=f"{robot}:{uuid.uuid4().hex}", key=tuple(key),
                           points=tuple((float(x), float(y)) for x, y in points), hit=hit,
                           see=see, distance=float(distance), robot=robot, physical=physical,
                           time=time.time())

    @property
    def pending(self) -> int:
        """Observations not yet acknowledged by the store."""
        return len(self._pending)

    def _send_pending(self) -> None:
        while self._pending:
            # a journal may hold observations of several robots (a worker restarted with
            # another id): each robot's go on its own key
            robot = next(iter(self._pending.values())).robot
            batch = [o for o in self._pending.values() if o.robot == robot][:MAX_OBSERVATIONS]
            try:
                ack = self._observe(robot, batch)
            except MemoRequestError as exc:
                if exc.code in ("internal", "unregistered"):
                    raise  # kept: sent again later, e.g. once an operator registered the robot
                # refused as invalid: sending it again would be refused again
                self._forget([o.obs_id for o in batch])
                raise
            self._forget([*ack.accepted, *ack.duplicate])

    def _forget(self, ids: list[str]) -> None:
        for obs_id in ids:
            self._pending.pop(obs_id, None)
        if self.journal is not None and ids:
            self.journal.ack_observations(ids)

    # counters -----------------------------------------------------------------------------

    def count(self, counters: Counters) -> None:
        """Add increments to what the next report carries."""
        self._unsent = self._unsent + counters

    @property
    def unreported(self) -> Counters:
        """Counted but not yet acknowledged by the store (sealed reports and the rest)."""
        total = self._unsent
        for counters in self._reports.values():
            total = total + counters
        return total

    def _seal(self) -> None:
        # while a sealed report waits for its acknowledgement, later counts are merged into
        # the next one instead of piling up one report per evaluation
        if self._unsent.is_zero() or self._reports:
            return
        if self.journal is not None:
            self._seq = self.journal.add_report(self._unsent.to_wire())
        else:
            self._seq += 1
        self._reports[self._seq] = self._unsent
        self._unsent = Counters()

    def _send_reports(self) -> None:
        for seq in sorted(self._reports):
            message = Report(self.spec.name, self.client_id, seq, self._reports[seq])
            ReportAck.decode(self._request("report", message.encode()))
            del self._reports[seq]
            if self.journal is not None:
                self.journal.ack_report(seq)

    def flush(self, retry: bool = True) -> bool:
        """Seal the counters and send everything pending; True when the store has it all.

        With ``retry`` False a store that did not answer recently is not asked again before
        ``retry_s`` has passed (what is pending stays in the journal).
        """
        self._seal()
        if retry:
            self._retry_at = 0.0
        if not self._contact():
            return False
        self._seal()  # the counts merged while a report was pending
        self._send_reports()
        return not self._pending and not self._reports and self._unsent.is_zero()

    # lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """Flush what can be flushed (the journal keeps the rest), then let go."""
        try:
            self.flush()
        except (MemoError, TransportError) as exc:
            log.warning("memo client closing with unsent data: %s", exc)
        self._release()

    def _release(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._subscriber.undeclare()
        if self.journal is not None:
            self.journal.close()

    def __enter__(self) -> MemoClient:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def _found(reply: EntryColumns | list[Entry | None]) -> np.ndarray:
    if isinstance(reply, EntryColumns):
        return reply.found if reply.found is not None else np.ones(len(reply), bool)
    return np.array([e is not None for e in reply], bool)
