"""The store's in-memory index of one space: every committed entry, held in numpy columns.

Look-ups and scans are answered from it without SQL. A space may declare any capacity (a
7-joint arm has 60^7 keys), so nothing here is sized by the capacity: keys are flat indices in
sorted ``int64`` arrays searched with :func:`numpy.searchsorted`, and the memory grows with the
entries only. New keys first go into a small sorted *run* that is merged into the main arrays
once it holds ``MERGE_AT`` keys, so a new key costs O(run) and not O(entries). Each entry's
values live in append-only columns (grown by doubling) at a row that never moves; a key seen
again is updated in place.

SQLite stays the source of truth: :class:`memo_store.MemoStorage` builds the index from the
committed ``entries`` rows and applies each observe transaction's entries only after its
COMMIT returned, so the index never holds what the database might not.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from ._columns import EntryColumns
from ._messages import Entry
from ._space import SpaceSpec

__all__ = ["MERGE_AT", "SpaceIndex"]

MERGE_AT = 4096
"""Keys the sorted run of new keys holds before it is merged into the main arrays."""
_FIRST_ROWS = 1024
_INT_COLUMNS = ("count", "hits", "sees", "first_robot", "last_robot")
_FLOAT_COLUMNS = ("distance", "spread", "first_time", "last_time")


class SpaceIndex:
    """Every committed entry of one space; safe to share between threads."""

    def __init__(self, spec: SpaceSpec) -> None:
        self.spec = spec
        self._lock = threading.Lock()
        self._keys = np.empty(0, np.int64)
        """Flat indices of the main arrays, ascending."""
        self._rows = np.empty(0, np.int64)
        """Row of each key of ``_keys``."""
        self._run_keys = np.empty(0, np.int64)
        self._run_rows = np.empty(0, np.int64)
        self._size = 0
        self._points = np.empty((_FIRST_ROWS, spec.marks, 2), np.float64)
        self._ints = {name: np.empty(_FIRST_ROWS, np.int64) for name in _INT_COLUMNS}
        self._floats = {name: np.empty(_FIRST_ROWS, np.float64) for name in _FLOAT_COLUMNS}
        self._robots: list[str] = []
        self._robot_ids: dict[str, int] = {}

    def __len__(self) -> int:
        return self._size

    # building and keeping in step ---------------------------------------------------------

    def load(self, rows: Iterable[Sequence[Any]]) -> None:
        """Fill an empty index from ``entries`` rows (``key, points, m2, distance, count,
        hits, sees, first_robot, first_time, last_robot, last_time``) in ascending key order."""
        rows = list(rows)
        if not rows:
            return
        self._reserve(len(rows))
        n = len(rows)
        keys, points, m2, distance, count, hits, sees, first_r, first_t, last_r, last_t = (
            list(column) for column in zip(*rows, strict=True))
        # one JSON document for every entry's points parses far faster than one per row
        self._points[:n] = np.asarray(json.loads("[" + ",".join(points) + "]"), np.float64)
        counts = np.asarray(count, np.int64)
        spread = np.sqrt(np.maximum(np.asarray(m2, np.float64), 0.0)
                         / (counts * self.spec.marks))
        for name, values in (("count", counts), ("hits", hits), ("sees", sees),
                             ("first_robot", [self._robot(r) for r in first_r]),
                             ("last_robot", [self._robot(r) for r in last_r])):
            self._ints[name][:n] = values
        for name, values in (("distance", distance), ("spread", spread),
                             ("first_time", first_t), ("last_time", last_t)):
            self._floats[name][:n] = values
        self._keys = np.asarray(keys, np.int64)
        self._rows = np.arange(n, dtype=np.int64)
        self._size = n

    def apply(self, entries: Iterable[Entry]) -> None:
        """Take committed entries (each the key's whole state after its observation)."""
        with self._lock:
            added: dict[int, int] = {}
            for entry in entries:
                flat = self.spec.index(entry.key)
                row = added.get(flat)
                if row is None:
                    row = self._row_of(flat)
                if row < 0:
                    row = added[flat] = self._append()
                self._put(row, entry)
            if added:
                self._add_keys(np.fromiter(added, np.int64, len(added)),
                               np.fromiter(added.values(), np.int64, len(added)))

    def _put(self, row: int, entry: Entry) -> None:
        self._points[row] = entry.points
        ints, floats = self._ints, self._floats
        ints["count"][row], ints["hits"][row], ints["sees"][row] = (entry.count, entry.hits,
                                                                   entry.sees)
        ints["first_robot"][row] = self._robot(entry.first_robot)
        ints["last_robot"][row] = self._robot(entry.last_robot)
        floats["distance"][row], floats["spread"][row] = entry.distance, entry.spread
        floats["first_time"][row], floats["last_time"][row] = entry.first_time, entry.last_time

    def _robot(self, name: str) -> int:
        known = self._robot_ids.get(name)
        if known is None:
            known = self._robot_ids[name] = len(self._robots)
            self._robots.append(name)
        return known

    def _append(self) -> int:
        self._reserve(self._size + 1)
        self._size += 1
        return self._size - 1

    def _reserve(self, rows: int) -> None:
        have = len(self._points)
        if rows <= have:
            return
        grown = max(rows, 2 * have)
        self._points = _grow(self._points, grown)
        self._ints = {name: _grow(a, grown) for name, a in self._ints.items()}
        self._floats = {name: _grow(a, grown) for name, a in self._floats.items()}

    def _add_keys(self, keys: np.ndarray, rows: np.ndarray) -> None:
        run_keys = np.concatenate([self._run_keys, keys])
        order = np.argsort(run_keys, kind="stable")
        self._run_keys, self._run_rows = run_keys[order], np.concatenate(
            [self._run_rows, rows])[order]
        if len(self._run_keys) >= MERGE_AT:
            self._merge_run()

    def _merge_run(self) -> None:
        if not len(self._run_keys):
            return
        at = np.searchsorted(self._keys, self._run_keys)
        self._keys = np.insert(self._keys, at, self._run_keys)
        self._rows = np.insert(self._rows, at, self._run_rows)
        self._run_keys = self._run_keys[:0]
        self._run_rows = self._run_rows[:0]

    # reads --------------------------------------------------------------------------------

    def _row_of(self, flat: int) -> int:
        return int(self._rows_of(np.array([flat], np.int64))[0])

    def _rows_of(self, flat: np.ndarray) -> np.ndarray:
        """Row of each flat index, -1 where the space holds no entry."""
        rows = _search(self._keys, self._rows, flat)
        if len(self._run_keys):
            missing = rows < 0
            if missing.any():
                rows[missing] = _search(self._run_keys, self._run_rows, flat[missing])
        return rows

    def lookup(self, flat: np.ndarray) -> EntryColumns:
        """The entries of ``flat`` (any order, repeats allowed), with ``found`` per index."""
        flat = np.asarray(flat, np.int64)
        with self._lock:
            rows = self._rows_of(flat)
            found = rows >= 0
            return self._columns(flat[found], rows[found], found=found)

    def scan(self, after: int, limit: int) -> EntryColumns:
        """Up to ``limit`` entries with a flat index above ``after``, ascending; ``next`` is the
        ``after`` of the following page (-1: this page is the last)."""
        with self._lock:
            self._merge_run()
            start = int(np.searchsorted(self._keys, after, side="right"))
            keys = self._keys[start:start + limit]
            rows = self._rows[start:start + limit]
            after_next = int(keys[-1]) if len(keys) == limit else -1
            return self._columns(keys, rows, next_after=after_next)

    def _columns(self, flat: np.ndarray, rows: np.ndarray, found: np.ndarray | None = None,
                 next_after: int = -1) -> EntryColumns:
        ints = {name: a[rows] for name, a in self._ints.items()}
        # only the robots of these rows travel, renumbered
        used, inverse = np.unique(np.concatenate([ints["first_robot"], ints["last_robot"]]),
                                  return_inverse=True)
        inverse = inverse.reshape(-1)
        return EntryColumns(
            space=self.spec.name, flat=np.array(flat, np.int64), points=self._points[rows],
            distance=self._floats["distance"][rows], count=ints["count"],
            hits=ints["hits"], sees=ints["sees"], spread=self._floats["spread"][rows],
            first_robot=inverse[:len(rows)], first_time=self._floats["first_time"][rows],
            last_robot=inverse[len(rows):], last_time=self._floats["last_time"][rows],
            robots=tuple(self._robots[i] for i in used.tolist()), found=found,
            next=next_after)

    def nbytes(self) -> int:
        """Bytes held by the index's arrays (allocated, including room to grow)."""
        arrays = [self._keys, self._rows, self._run_keys, self._run_rows, self._points,
                  *self._ints.values(), *self._floats.values()]
        return sum(a.nbytes for a in arrays) + sum(len(r) + 49 for r in self._robots)


def _grow(array: np.ndarray, rows: int) -> np.ndarray:
    grown = np.empty((rows, *array.shape[1:]), array.dtype)
    grown[:len(array)] = array
    return grown


def _search(keys: np.ndarray, rows: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    out = np.full(len(wanted), -1, np.int64)
    if not len(keys) or not len(wanted):
        return out
    at = np.minimum(np.searchsorted(keys, wanted), len(keys) - 1)
    present = keys[at] == wanted
    out[present] = rows[at[present]]
    return out

