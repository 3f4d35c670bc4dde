"""The robot registry: kept in the store's database, enforced by a store that requires it."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path
from typing import Any

import pytest

from memo_store import (
    MemoClient,
    MemoRequestError,
    MemoService,
    MemoStorage,
    ObserveAck,
    OpenSpace,
    RegistryError,
    query_stats,
    request,
    wait_for_store,
)
from schemas import Keys, open_session, pack

from .conftest import PHYSICAL, SPACE, InProcessStore, observation_wire

KEYS = Keys()


# ------------------------------------------------------------------ the registry itself
def test_a_registration_keeps_who_and_when_and_survives_a_reopen(tmp_path: Path) -> None:
    before = time.time()
    with _storage(tmp_path) as storage:
        done, new = storage.registry.register(SPACE.name, "arm1", "alice@lab")
        assert new and (done.space, done.robot, done.by) == (SPACE.name, "arm1", "alice@lab")
        assert before <= done.time <= time.time()
        again, new = storage.registry.register(SPACE.name, "arm1", "bob@lab")
        assert not new and again == done  # the first registration stands
    with _storage(tmp_path) as reopened:
        assert reopened.registry.robots() == [done]
        assert reopened.registry.is_registered(SPACE.name, "arm1")


def test_registrations_are_per_space_and_listed_in_order(tmp_path: Path) -> None:
    with _storage(tmp_path) as storage:
        for space, robot in ((SPACE.name, "b"), (PHYSICAL.name, "a"), (SPACE.name, "a")):
            storage.registry.register(space, robot, "op")
        assert [(r.space, r.robot) for r in storage.registry.robots()] == [
            (PHYSICAL.name, "a"), (SPACE.name, "a"), (SPACE.name, "b")]
        assert [r.robot for r in storage.registry.robots(PHYSICAL.name)] == ["a"]
        assert not storage.registry.is_registered(PHYSICAL.name, "b")


def test_unregistering_withdraws_one_robot_of_one_space(tmp_path: Path) -> None:
    with _storage(tmp_path) as storage:
        storage.registry.register(SPACE.name, "arm1", "op")
        storage.registry.register(PHYSICAL.name, "arm1", "op")
        assert storage.registry.unregister(SPACE.name, "arm1")
        assert not storage.registry.unregister(SPACE.name, "arm1")
        assert not storage.registry.is_registered(SPACE.name, "arm1")
        assert storage.registry.is_registered(PHYSICAL.name, "arm1")


@pytest.mark.parametrize("space, robot, by", [
    pytest.param("a/b", "arm1", "op", id="space-with-a-slash"),
    pytest.param(SPACE.name, "*", "op", id="wildcard-robot"),
    pytest.param(SPACE.name, "x" * 65, "op", id="robot-name-too-long"),
    pytest.param(SPACE.name, "arm1", "", id="nobody-registers"),
    pytest.param(SPACE.name, "arm1", "op\n", id="operator-with-a-newline"),
])
def test_bad_names_are_not_registered(tmp_path: Path, space: str, robot: str, by: str) -> None:
    with _storage(tmp_path) as storage:
        with pytest.raises(RegistryError):
            storage.registry.register(space, robot, by)
        assert storage.registry.robots() == []


def _storage(tmp_path: Path) -> closing[MemoStorage]:
    return closing(MemoStorage(tmp_path / "memo.db"))


# ------------------------------------------------------------------ a store that requires it
@pytest.fixture
def closed(router: str, tmp_path: Path) -> Iterator[MemoService]:
    """A store started with ``require_registration``, its space declared."""
    session = open_session("client", connect=[router])
    storage = MemoStorage(tmp_path / "memo.db")
    service = MemoService(session, storage, require_registration=True).start()
    try:
        wait_for_store(session)
        request(session, KEYS.memo(SPACE.name, "open"), OpenSpace(SPACE).encode(), 5.0)
        yield service
    finally:
        service.close()
        storage.close()
        session.close()


def _send(session: Any, robot: str | None, *observations: dict[str, Any]) -> ObserveAck:
    """One observe request, on the robot's key (None: the key without a robot)."""
    key = KEYS.memo_observe(SPACE.name, robot) if robot else KEYS.memo(SPACE.name, "observe")
    payload = pack("memo_observe", {"space": SPACE.name, "observations": list(observations)})
    return ObserveAck.decode(request(session, key, payload, timeout_s=5.0))


def _refused(session: Any, robot: str | None, *observations: dict[str, Any]
             ) -> MemoRequestError:
    with pytest.raises(MemoRequestError) as refused:
        _send(session, robot, *observations)
    return refused.value


def _stored(service: MemoService) -> int:
    return service.storage.totals(SPACE.name)[0].observations


@pytest.mark.integration
def test_a_closed_store_refuses_an_unregistered_robot_and_says_how_to_register_it(
        closed: MemoService, session: Any) -> None:
    refused = _refused(session, "r1", observation_wire([1, 1, 1], "r1:a"),
                       observation_wire([1, 1, 2], "r1:b"))
    assert refused.code == "unregistered"
    for named in ("'r1'", SPACE.name, f"evofleet memo register --db {closed.storage.path} "
                  f"--space {SPACE.name} --robot r1"):
        assert named in refused.reason
    assert _stored(closed) == 0 and closed.refused == 1


@pytest.mark.integration
def test_a_registration_applies_at_once_to_a_running_store(closed: MemoService, session: Any,
                                                           tmp_path: Path) -> None:
    # as `evofleet memo register` does: another connection to the same database file
    with _storage(tmp_path) as operator:
        operator.registry.register(SPACE.name, "r1", "op")
    assert _send(session, "r1", observation_wire([1, 1, 1], "r1:a")).accepted == ("r1:a",)
    with _storage(tmp_path) as operator:
        operator.registry.unregister(SPACE.name, "r1")
    assert _refused(session, "r1", observation_wire([1, 1, 2], "r1:b")).code == "unregistered"
    assert _stored(closed) == 1


@pytest.mark.integration
def test_a_closed_store_refuses_the_key_without_a_robot(closed: MemoService,
                                                        session: Any) -> None:
    closed.storage.registry.register(SPACE.name, "r1", "op")
    refused = _refused(session, None, observation_wire([1, 1, 1], "r1:a"))
    assert refused.code == "bad_request"
    assert KEYS.memo_observe(SPACE.name, "<robot>") in refused.reason
    assert _stored(closed) == 0


@pytest.mark.integration
@pytest.mark.parametrize("require", [False, True], ids=["open-store", "closed-store"])
def test_an_observation_naming_another_robot_than_its_key_is_refused(
        router: str, session: Any, tmp_path: Path, require: bool) -> None:
    with open_session("client", connect=[router]) as own, \
            _storage(tmp_path) as storage, \
            MemoService(own, storage, require_registration=require):
        wait_for_store(session)
        request(session, KEYS.memo(SPACE.name, "open"), OpenSpace(SPACE).encode(), 5.0)
        for robot in ("r1", "r2"):
            storage.registry.register(SPACE.name, robot, "op")
        refused = _refused(session, "r1", observation_wire([1, 1, 1], "r1:a"),
                           observation_wire([1, 1, 2], "r2:b", robot="r2"))
        assert refused.code == "bad_request"
        assert "'r2'" in refused.reason and "'r1'" in refused.reason
        assert storage.totals(SPACE.name)[0].observations == 0  # not even r1's own


@pytest.mark.integration
def test_an_open_store_takes_any_robot_on_either_key(store: InProcessStore,
                                                     session: Any) -> None:
    request(session, KEYS.memo(SPACE.name, "open"), OpenSpace(SPACE).encode(), 5.0)
    assert _send(session, "r1", observation_wire([1, 1, 1], "r1:a")).accepted == ("r1:a",)
    assert _send(session, None, observation_wire([1, 1, 2], "r9:b", robot="r9")).accepted == (
        "r9:b",)


@pytest.mark.integration
def test_a_client_keeps_an_unregistered_robots_observations_until_it_is_registered(
        closed: MemoService, session: Any, tmp_path: Path) -> None:
    journal = tmp_path / "w.journal"
    client = MemoClient(session, SPACE, journal=journal)
    observation = client.new_observation((2, 2, 2), [(1.0, 1.0)] * 4, False, True, 5.0, "r1",
                                          physical=False)
    with pytest.raises(MemoRequestError, match="not registered"):
        client.record(observation)
    assert client.pending == 1 and _stored(closed) == 0
    client.close()  # the journal keeps it
    closed.storage.registry.register(SPACE.name, "r1", "op")
    with MemoClient(session, SPACE, journal=journal) as restarted:
        assert restarted.pending == 0  # sent again on opening, and taken
    assert [o["robot"] for o in closed.storage.observations_of(SPACE.name, (2, 2, 2))] == ["r1"]


@pytest.mark.integration
def test_a_client_sends_each_robots_observations_on_its_own_key(
        closed: MemoService, session: Any) -> None:
    for robot in ("r1", "r2"):
        closed.storage.registry.register(SPACE.name, robot, "op")
    with MemoClient(session, SPACE) as client:
        client.record_many([client.new_observation((3, 3, i), [(1.0, 1.0)] * 4, False, True,
                                                   5.0, robot, physical=False)
                            for i, robot in enumerate(("r1", "r2", "r1"))])
        assert client.pending == 0
    assert _stored(closed) == 3 and closed.refused == 0
    totals = query_stats(session)["spaces"][SPACE.name]
    assert totals["observations"] == 3
