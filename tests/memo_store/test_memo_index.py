"""The store's in-memory index: always the committed rows of SQLite, across restarts,
concurrent observe and look-up, rolled back transactions and merges of new keys."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from memo_store import Entry, MemoStorage, Observation, SpaceSpec
from memo_store._index import MERGE_AT
from memo_store._storage import _entry

from .conftest import PHYSICAL, SPACE


def _obs(obs_id: str, key: tuple[int, ...], dx: float = 0.0, hit: bool = False,
         robot: str = "r1", physical: bool = False) -> Observation:
    points = tuple((10.0 * i + dx, 20.0 * i - dx) for i in range(4))
    return Observation(obs_id=obs_id, key=key, points=points, hit=hit, see=dx > 0,
                       distance=50.0 + dx, robot=robot, physical=physical,
                       time=1000.0 + abs(dx))


def _from_sql(storage: MemoStorage, spec: SpaceSpec) -> dict[tuple[int, ...], Entry]:
    """Every entry of ``spec`` as SQLite holds it, read past the index."""
    rows = storage._db.execute("SELECT * FROM entries WHERE space = ?", (spec.name,))
    return {entry.key: entry for entry in (_entry(spec, row) for row in rows)}


def _from_index(storage: MemoStorage, spec: SpaceSpec) -> dict[tuple[int, ...], Entry]:
    entries, after = [], -1
    while True:
        page, after = storage.scan(spec.name, after, 1000)
        entries += page
        if after < 0:
            return {entry.key: entry for entry in entries}


def _varied(rng: np.random.Generator, count: int, prefix: str) -> list[Observation]:
    """Observations over few keys, so that many are repeats, some disagreements."""
    keys = rng.integers(0, 6, size=(count, 3))
    return [_obs(f"{prefix}{i}", tuple(int(v) for v in key), dx=float(rng.normal(0, 8)),
                 hit=bool(rng.random() < 0.2), robot=f"r{i % 3}")
            for i, key in enumerate(keys)]


def test_index_equals_sqlite_after_writes_and_after_a_restart(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    storage = MemoStorage(tmp_path / "memo.db")
    storage.open_space(SPACE)
    storage.open_space(PHYSICAL)
    for batch in range(5):
        storage.observe(SPACE.name, tuple(_varied(rng, 40, f"b{batch}-")))
    storage.observe(PHYSICAL.name, (_obs("p1", (1, 1, 1), physical=True),))
    expected = _from_sql(storage, SPACE)
    assert _from_index(storage, SPACE) == expected and len(expected) > 50
    assert sum(e.count for e in expected.values()) == 200
    assert storage.totals(SPACE.name)[0].disagreements > 0
    storage.close()

    again = MemoStorage(tmp_path / "memo.db")  # a restarted store builds its index from disk
    assert _from_index(again, SPACE) == expected
    assert list(_from_index(again, PHYSICAL)) == [(1, 1, 1)]  # the kinds stay apart
    assert again.lookup(SPACE.name, ((5, 5, 5), (9, 9, 9)))[1] is None
    again.observe(SPACE.name, tuple(_varied(rng, 30, "after-")))
    assert _from_index(again, SPACE) == _from_sql(again, SPACE)
    again.close()


def test_many_new_keys_merge_into_the_index_and_stay_found(tmp_path: Path) -> None:
    storage = MemoStorage(tmp_path / "memo.db")
    storage.open_space(SPACE)
    flat = np.random.default_rng(3).choice(SPACE.capacity, size=MERGE_AT + 500, replace=False)
    keys = [SPACE.key(int(i)) for i in flat]
    for start in range(0, len(keys), 1000):
        storage.observe(SPACE.name, tuple(_obs(f"k{start + i}", k)
                                          for i, k in enumerate(keys[start:start + 1000])))
    found = storage.lookup_columns(SPACE.name, np.concatenate([flat, [flat.max() + 1]]))
    assert found.found is not None and found.found.tolist() == [True] * len(flat) + [False]
    assert found.flat.tolist() == flat.tolist()
    assert _from_index(storage, SPACE) == _from_sql(storage, SPACE)
    storage.close()


def test_a_rolled_back_transaction_never_reaches_the_index(tmp_path: Path,
                                                            monkeypatch: Any) -> None:
    storage = MemoStorage(tmp_path / "memo.db")
    storage.open_space(SPACE)
    storage.observe(SPACE.name, (_obs("a", (1, 2, 3)),))
    calls = []

    def failing(*args: Any) -> None:
        calls.append(args)
        raise OSError("disk went away")

    monkeypatch.setattr(storage, "_check_agreement", failing)
    with pytest.raises(OSError):  # the first observation merged, the second one fails
        storage.observe(SPACE.name, (_obs("b", (4, 5, 6)), _obs("c", (1, 2, 3), dx=1.0)))
    assert calls
    assert storage.lookup(SPACE.name, ((4, 5, 6),)) == [None]
    assert storage.lookup(SPACE.name, ((1, 2, 3),))[0].count == 1  # type: ignore[union-attr]
    assert _from_index(storage, SPACE) == _from_sql(storage, SPACE)
    storage.close()


def test_concurrent_look_ups_see_only_committed_states(tmp_path: Path) -> None:
    storage = MemoStorage(tmp_path / "memo.db")
    storage.open_space(SPACE)
    keys = [(a, b, 0) for a in range(8) for b in range(8)]
    flat = np.array([SPACE.index(k) for k in keys], np.int64)
    batches = [tuple(_obs(f"w{n}-{i}", k, dx=float(n % 5)) for i, k in enumerate(keys))
               for n in range(12)]
    done = threading.Event()
    seen: list[np.ndarray] = []
    failures: list[str] = []

    def writer() -> None:
        try:
            for batch in batches:  # each batch adds one observation to every key
                storage.observe(SPACE.name, batch)
        finally:
            done.set()

    def reader() -> None:
        level = 0
        while not done.is_set():
            reply = storage.lookup_columns(SPACE.name, flat)
            counts = np.zeros(len(flat), np.int64)
            counts[reply.found] = reply.count
            if len(set(counts.tolist())) != 1:  # a batch is one transaction: all or nothing
                failures.append(f"a half-applied batch: counts {sorted(set(counts))}")
            if counts[0] < level:
                failures.append(f"went back from {level} to {counts[0]} observations")
            level = int(counts[0])
            seen.append(counts)

    threads = [threading.Thread(target=writer), threading.Thread(target=reader),
               threading.Thread(target=reader)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    assert not failures, failures[:3]
    assert len({int(c[0]) for c in seen}) > 2, "the readers ran while the batches came in"
    assert _from_index(storage, SPACE) == _from_sql(storage, SPACE)
    assert {e.count for e in _from_index(storage, SPACE).values()} == {len(batches)}
    storage.close()
