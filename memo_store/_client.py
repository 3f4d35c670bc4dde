"""The worker-side memo client: a local cache that reads through to the store in batches.

One client serves one worker in one space (it is not thread-safe). It

* keeps every entry it has seen in a local cache, filled at start by scanning the space, kept
  current by the space's new-observation events, and read through to the store on a local miss
  (the wanted key and its uncached grid neighbours in one batch);
* records the robot's observations: each goes to the journal (fsynced), into the cache, and to
  the store as an acknowledged query; unacknowledged ones are sent again later (after a store
  restart, or by a client opened on the same journal after a worker restart), and the store
  keeps each observation id once;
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

from ._counters import Counters
from ._errors import MemoError, MemoRequestError, StoreUnavailableError
from ._journal import Journal
from ._messages import (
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
        self._cache: dict[int, Entry] = {}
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

    def _request(self, verb: str, payload: bytes) -> bytes:
        key = self.keys.memo(self.spec.name, verb)
        try:
            return request(self.session, key, payload, self.timeout_s)
        except MemoRequestError as exc:
            if exc.code != "unknown_space" or verb == "open":
                raise
        # the store lost the space (a new database): declare it again, once
        self._opened = False
        self._open()
        return request(self.session, key, payload, self.timeout_s)

    def refresh(self) -> int:
        """Read every entry of the space from the store into the cache; returns how many."""
        after, count = -1, 0
        while True:
            reply = Entries.decode(self._request("scan", Scan(self.spec.name, after).encode()),
                                   self.spec)
            for entry in reply.entries:
                if entry is not None:
                    self._remember(entry)
                    count += 1
            if reply.next < 0:
                return count
            after = reply.next

    # the cache ----------------------------------------------------------------------------

    def _remember(self, entry: Entry, provisional: bool = False) -> None:
        index = self.spec.index(entry.key)
        known = self._cache.get(index)
        if known is not None and (provisional or known.count > entry.count):
            return
        self._cache[index] = entry
        if self._free is not None:
            self._free[index] = not entry.hit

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
        return self._cache.get(self.spec.index(key))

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
            found = self.lookup(wanted)
        except StoreUnavailableError:
            self._retry_at = time.monotonic() + self.retry_s
            return None
        except MemoRequestError as exc:
            if exc.code != "internal":
                raise
            log.warning("memo look-up failed, counting a miss: %s", exc.reason)
            return None
        return found[0]

    def lookup(self, keys: Sequence[Sequence[int]]) -> list[Entry | None]:
        """Ask the store for ``keys`` in one batch and cache what it knows."""
        if time.monotonic() < self._retry_at:
            raise StoreUnavailableError("the memo store did not answer recently; retrying "
                                        f"after {self.retry_s:g} s")
        if not self._opened:
            self._open()
        self.store_lookups += 1
        message = Lookup(self.spec.name, tuple(tuple(k) for k in keys))
        reply = Entries.decode(self._request("lookup", message.encode()), self.spec)
        for entry in reply.entries:
            if entry is not None:
                self._remember(entry)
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
        return list(self._cache.values())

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
        known = self._cache.get(self.spec.index(obs.key))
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
            batch = list(self._pending.values())[:MAX_OBSERVATIONS]
            message = Observe(self.spec.name, tuple(batch))
            try:
                ack = ObserveAck.decode(self._request("observe", message.encode()))
            except MemoRequestError as exc:
                if exc.code == "internal":
                    raise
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
