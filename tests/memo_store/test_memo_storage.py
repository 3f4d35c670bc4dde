"""The embedded database: entries with count and spread, idempotent writes, exact reports."""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path

import pytest

from memo_store import (
    Counters,
    MemoRequestError,
    MemoStorage,
    Observation,
    SpaceSpec,
    StorageError,
)

from .conftest import SPACE


def _obs(obs_id: str, key: tuple[int, int, int], dx: float = 0.0, hit: bool = False,
         robot: str = "r1", time: float = 1000.0) -> Observation:
    points = tuple((10.0 * i + dx, 20.0 * i) for i in range(4))
    return Observation(obs_id=obs_id, key=key, points=points, hit=hit, see=True,
                       distance=50.0 + dx, robot=robot, physical=False, time=time)


@pytest.fixture
def storage(tmp_path: Path) -> MemoStorage:
    db = MemoStorage(tmp_path / "memo.db")
    db.open_space(SPACE)
    return db


def test_database_runs_in_wal_mode_with_full_sync(storage: MemoStorage) -> None:
    with sqlite3.connect(storage.path) as other:
        assert other.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert storage._db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL


def test_entries_keep_count_mean_and_spread(storage: MemoStorage) -> None:
    accepted, duplicate = storage.observe(SPACE.name, (
        _obs("a", (1, 2, 3), dx=-1.0, robot="r1", time=10.0),
        _obs("b", (1, 2, 3), dx=+1.0, robot="r2", time=20.0, hit=True)))
    assert [o.obs_id for o, _ in accepted] == ["a", "b"] and duplicate == []
    entry = storage.lookup(SPACE.name, ((1, 2, 3),))[0]
    assert entry is not None
    assert entry.count == 2 and entry.hits == 1 and entry.hit  # a tie counts as a collision
    assert entry.points[0] == (0.0, 0.0) and entry.distance == 50.0
    # every x deviates by 1 px from the mean, every y by 0: RMS distance 1 px
    assert math.isclose(entry.spread, 1.0)
    assert (entry.first_robot, entry.last_robot, entry.last_time) == ("r1", "r2", 20.0)
    rows = storage.observations_of(SPACE.name, (1, 2, 3))
    assert [r["robot"] for r in rows] == ["r1", "r2"] and rows[0]["physical"] == 0


def test_the_same_observation_id_is_stored_once(storage: MemoStorage) -> None:
    storage.observe(SPACE.name, (_obs("a", (0, 0, 0)),))
    accepted, duplicate = storage.observe(SPACE.name, (_obs("a", (0, 0, 0)), _obs("b", (0, 0, 1))))
    assert [o.obs_id for o, _ in accepted] == ["b"] and duplicate == ["a"]
    assert storage.lookup(SPACE.name, ((0, 0, 0),))[0].count == 1  # type: ignore[union-attr]
    totals = storage.totals(SPACE.name)[0]
    assert (totals.entries, totals.observations) == (2, 2)


def test_reports_count_once_per_sequence_number(storage: MemoStorage) -> None:
    one = Counters(lookups=10, hits=7, misses=3, physical_moves=3, virtual_moves=7,
                   robot_time_s=3.0, estimated_time_without_memo_s=10.0)
    assert storage.report(SPACE.name, "c1", 1, one) is False
    assert storage.report(SPACE.name, "c1", 1, one) is True
    assert storage.report(SPACE.name, "c2", 1, one) is False
    assert storage.report(SPACE.name, "c1", 2, one) is False
    assert storage.totals(SPACE.name)[0].counters == one + one + one


def test_everything_is_there_after_reopening(tmp_path: Path) -> None:
    first = MemoStorage(tmp_path / "memo.db")
    first.open_space(SPACE)
    first.observe(SPACE.name, tuple(_obs(f"o{i}", (i, 0, 0)) for i in range(5)))
    first.close()
    again = MemoStorage(tmp_path / "memo.db")
    assert again.spaces() == [SPACE]
    entries = again.lookup(SPACE.name, tuple((i, 0, 0) for i in range(6)))
    assert [e is not None for e in entries] == [True] * 5 + [False]
    scanned, after = again.scan(SPACE.name, -1, 3)
    rest, end = again.scan(SPACE.name, after, 3)
    assert [e.key for e in scanned + rest] == [(i, 0, 0) for i in range(5)] and end == -1


def test_spaces_are_declared_once_with_one_spec(storage: MemoStorage) -> None:
    assert storage.open_space(SPACE).spec == SPACE
    other = SpaceSpec(name=SPACE.name, world="elsewhere")
    with pytest.raises(MemoRequestError) as refused:
        storage.open_space(other)
    assert refused.value.code == "conflict"
    with pytest.raises(MemoRequestError) as unknown:
        storage.lookup("no.such.space", ((0, 0, 0),))
    assert unknown.value.code == "unknown_space"


def test_a_database_of_another_schema_version_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "old.db"
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE t (x)")
        db.execute("PRAGMA user_version = 7")
    with pytest.raises(StorageError, match="schema version 7"):
        MemoStorage(path)
