"""Memo integrity: contradicting observations are recorded as disagreements, never silently
folded in; invalid observations never reach the journal, the cache or the database."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest

from memo_store import (
    MemoClient,
    MemoError,
    MemoStorage,
    Observation,
    SpaceSpec,
    format_stats,
    query_stats,
    stats_body,
)
from schemas import SchemaError

from .conftest import PHYSICAL, SPACE, InProcessStore

MARKS = ((160.0, 228.0), (160.0, 158.0), (160.0, 103.0), (160.0, 63.0))


def _obs(obs_id: str, key: tuple[int, int, int] = (4, 5, 6), *, dx: float = 0.0,
         hit: bool = False, robot: str = "r1", space: SpaceSpec = SPACE) -> Observation:
    """An observation whose hand mark (the last) is moved ``dx`` px to the right."""
    points = (*MARKS[:-1], (MARKS[-1][0] + dx, MARKS[-1][1]))
    return Observation(obs_id=obs_id, key=key, points=points, hit=hit, see=True,
                       distance=40.0, robot=robot, physical=space.physical, time=1000.0)


@pytest.fixture
def storage(tmp_path: Path) -> MemoStorage:
    db = MemoStorage(tmp_path / "memo.db")
    db.open_space(SPACE)
    return db


def test_observations_within_the_tolerance_agree(storage: MemoStorage) -> None:
    assert SPACE.tolerance > 3.0
    storage.observe(SPACE.name, (_obs("a"), _obs("b", dx=3.0), _obs("c", dx=-2.0)))
    assert storage.disagreements_of(SPACE.name) == []
    entry = storage.lookup(SPACE.name, ((4, 5, 6),))[0]
    assert entry is not None and entry.count == 3
    assert entry.points[-1][0] == pytest.approx(MARKS[-1][0] + 1.0 / 3.0)


def test_marks_beyond_the_tolerance_are_a_disagreement_kept_with_the_observation(
        storage: MemoStorage) -> None:
    far = SPACE.tolerance + 2.0
    storage.observe(SPACE.name, (_obs("a"), _obs("b", dx=far, robot="r2")))
    [recorded] = storage.disagreements_of(SPACE.name)
    assert recorded["obs_id"] == "b" and recorded["kind"] == "marks"
    assert recorded["key"] == (4, 5, 6) and recorded["robot"] == "r2"
    assert recorded["offset"] == pytest.approx(far) and recorded["entry_count"] == 1
    # stored and folded in too: nothing observed is dropped, the spread shows the dispute
    assert [r["obs_id"] for r in storage.observations_of(SPACE.name, (4, 5, 6))] == ["a", "b"]
    entry = storage.lookup(SPACE.name, ((4, 5, 6),))[0]
    assert entry is not None and entry.count == 2 and entry.spread > 0.0


def test_another_hit_flag_is_a_disagreement(storage: MemoStorage) -> None:
    storage.observe(SPACE.name, (_obs("a"), _obs("b", hit=True)))
    # the tie made the entry a collision: "c" agrees on the flag, not on the marks
    storage.observe(SPACE.name, (_obs("c", hit=True, dx=SPACE.tolerance * 3),))
    storage.observe(SPACE.name, (_obs("d", (7, 7, 7)),
                                 _obs("e", (7, 7, 7), hit=True, dx=SPACE.tolerance * 3)))
    recorded = storage.disagreements_of(SPACE.name)
    assert [(r["obs_id"], r["kind"]) for r in recorded] == [("b", "hit"), ("c", "marks"),
                                                            ("e", "hit+marks")]
    assert (recorded[0]["entry_hit"], recorded[0]["observed_hit"]) == (False, True)
    entry = storage.lookup(SPACE.name, ((4, 5, 6),))[0]
    assert entry is not None and entry.hits == 2 and entry.count == 3 and entry.hit


def test_a_duplicate_is_not_a_second_disagreement(storage: MemoStorage) -> None:
    storage.observe(SPACE.name, (_obs("a"), _obs("b", hit=True)))
    storage.observe(SPACE.name, (_obs("b", hit=True),))
    assert len(storage.disagreements_of(SPACE.name)) == 1


def test_stats_show_disagreements_per_space_and_in_total(storage: MemoStorage) -> None:
    storage.open_space(PHYSICAL)
    storage.observe(SPACE.name, (_obs("a"), _obs("b", hit=True)))
    storage.observe(PHYSICAL.name, (_obs("p", space=PHYSICAL),
                                    _obs("q", dx=50.0, space=PHYSICAL),
                                    _obs("r", dx=-50.0, space=PHYSICAL)))
    body = stats_body(storage.totals())
    assert body["spaces"][SPACE.name]["disagreements"] == 1
    assert body["spaces"][PHYSICAL.name]["disagreements"] == 2
    assert body["totals"]["disagreements"] == 3
    assert "disagreements 3" in format_stats(body)


def test_a_space_tolerance_is_part_of_its_spec() -> None:
    strict = dataclasses.replace(SPACE, tolerance=0.5)
    assert SpaceSpec.from_wire(strict.to_wire(), "test") == strict != SPACE
    older = {k: v for k, v in SPACE.to_wire().items() if k != "tolerance"}
    assert SpaceSpec.from_wire(older, "test").tolerance == SPACE.tolerance
    for bad in (-1.0, math.nan, math.inf, True):
        with pytest.raises(SchemaError, match="tolerance"):
            dataclasses.replace(SPACE, tolerance=bad)
        with pytest.raises(SchemaError, match="tolerance"):
            SpaceSpec.from_wire({**SPACE.to_wire(), "tolerance": bad}, "test")


def test_the_tolerance_decides(tmp_path: Path) -> None:
    strict = dataclasses.replace(SPACE, name="strict.space", tolerance=0.5)
    db = MemoStorage(tmp_path / "memo.db")
    db.open_space(strict)
    db.observe(strict.name, (_obs("a", space=strict), _obs("b", dx=1.0, space=strict)))
    assert [r["kind"] for r in db.disagreements_of(strict.name)] == ["marks"]


@pytest.mark.integration
def test_disagreements_reach_stats_over_zenoh(store: InProcessStore, session: Any) -> None:
    with MemoClient(session, SPACE) as client:
        client.record(_obs("r1:a"))
        client.record(_obs("r2:b", dx=SPACE.tolerance + 1.0, robot="r2"))
        assert client.flush()
    stats = query_stats(session)
    assert stats["spaces"][SPACE.name]["disagreements"] == 1
    assert stats["totals"]["disagreements"] == 1


@pytest.mark.integration
def test_a_collision_where_the_memo_said_free_leaves_the_sync_grid_at_once(
        store: InProcessStore, session: Any) -> None:
    with MemoClient(session, SPACE) as client:
        client.record(_obs("r1:a"))
        assert client.free_grid()[4, 5, 6]
        client.record(_obs("r1:b", hit=True))
        assert not client.free_grid()[4, 5, 6]


def _broken(**changes: Any) -> Observation:
    return dataclasses.replace(_obs("r1:x"), **changes)


@pytest.mark.integration
@pytest.mark.parametrize("observation", [
    _broken(points=MARKS[:3]),                        # a mark missing
    _broken(points=((math.nan, 0.0), *MARKS[1:])),    # not a number
    _broken(points=((2e6, 0.0), *MARKS[1:])),         # outside any image
    _broken(distance=-1.0),
    _broken(distance=math.inf),
    _broken(robot="no spaces allowed"),
], ids=["marks", "nan", "far", "negative", "infinite", "robot"])
def test_invalid_observations_are_never_journaled_cached_or_stored(
        store: InProcessStore, session: Any, tmp_path: Path, observation: Observation) -> None:
    journal = tmp_path / "client.journal"
    with MemoClient(session, SPACE, journal=journal) as client:
        with pytest.raises(MemoError, match="invalid observation"):
            client.record(observation)
        assert client.pending == 0 and client.peek(observation.key) is None
    with MemoClient(session, SPACE, journal=journal) as again:
        assert again.pending == 0
    assert query_stats(session)["totals"]["observations"] == 0
