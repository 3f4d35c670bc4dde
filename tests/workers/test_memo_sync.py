"""How a miss reaches the unknown configuration: sync paths, the two entries, the lower bound."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from coordinator import grow
from memo_store import (
    MemoClient,
    MemoService,
    MemoStorage,
    query_stats,
    segment_cells,
    wait_for_store,
)
from robot_agents import ArmObservation, Config, RobotStateError, SimArm, parse_world
from schemas import REACHING, free_endpoint, open_session
from workers import MEMO_ENTRIES, MemoSource, RobotClock, evaluate, memo_space_for

pytestmark = pytest.mark.integration

BLOCK = """format 1
image 320 240
base 160 228
target 234.9 120.1 5
start 22 30 30
steps 60
obstacle 150 40 172 85
"""
"""A block above the shoulder, the target to its right, the arm starting left of it."""


class WatchedArm(SimArm):
    """The ideal arm, checking every move against the truth: nothing before a move's end may
    collide, and only a move into a configuration the memo did not know may end in one."""

    def __init__(self, client: MemoClient | None = None) -> None:
        super().__init__(parse_world(BLOCK, name="T"), robot_id="arm-1")
        self.client = client
        self.moves: list[tuple[Config, Config]] = []

    def move_to(self, config: Config) -> ArmObservation:
        here = self.config
        cells = segment_cells(here, config)
        assert not any(self.geometry.observe(c).hit for c in cells[:-1]), (here, config)
        obs = super().move_to(config)
        if obs.hit and self.client is not None:
            assert self.client.peek(config) is None, f"{here} -> {config} hit a known collision"
        self.moves.append((here, config))
        return obs


class Needed:
    """A motion source wrapper remembering every configuration requested."""

    def __init__(self, source: MemoSource) -> None:
        self.source = source
        self.configs: set[Config] = set()

    def begin(self, start: Config) -> ArmObservation:
        self.configs.add(start)
        return self.source.begin(start)

    def move(self, current: Config, target: Config) -> ArmObservation:
        self.configs.add(target)
        return self.source.move(current, target)


@pytest.fixture(scope="module")
def fleet_sessions() -> Iterator[tuple[Any, Any]]:
    """One router for the module, a session for the stores and one for the clients."""
    endpoint = free_endpoint()
    with open_session("router", listen=[endpoint]), \
            open_session("client", connect=[endpoint]) as store_session, \
            open_session("client", connect=[endpoint]) as client:
        yield store_session, client


@pytest.fixture
def session(fleet_sessions: tuple[Any, Any], tmp_path: Path) -> Iterator[Any]:
    """The client session, with an empty store of the test's own serving."""
    store_session, client = fleet_sessions
    storage = MemoStorage(tmp_path / "memo.db")
    with MemoService(store_session, storage):
        wait_for_store(client)  # this store, not the last test's: that one is closed
        yield client
    storage.close()


def _programs(count: int, seed: int) -> list[Any]:
    rng = np.random.default_rng(seed)
    return [grow(REACHING, 5, rng, root_function=True) for _ in range(count)]


@pytest.mark.parametrize("entry", MEMO_ENTRIES)
def test_every_needed_configuration_is_observed_once_and_only_those(session: Any,
                                                                    entry: str) -> None:
    """The space's entries are the run's lower bound: one per distinct configuration needed."""
    robot = WatchedArm()
    with MemoClient(session, memo_space_for(robot)) as client:
        robot.client = client
        source = MemoSource(robot, client, RobotClock(), entry=entry)
        needed = Needed(source)
        for program in _programs(40, seed=11):
            evaluate(program, needed, robot.world.start, 60)
        assert source.flush()
        stats = query_stats(session)["spaces"][client.spec.name]
    assert stats["entries"] == len(needed.configs)
    assert stats["physical_moves"] == stats["misses"] == stats["entries"]
    assert len(robot.moves) == stats["physical_moves"] + stats["sync_moves"] - 1  # 1: reset
    assert any(robot.geometry.observe(c).hit for _, c in robot.moves)  # collisions were met


def test_a_line_entry_needs_no_sync_move_when_the_robot_sees_the_miss(session: Any) -> None:
    robot = WatchedArm()
    start = robot.world.start
    a, b = (start[0] + 1, start[1], start[2]), (start[0], start[1] + 1, start[2])
    with MemoClient(session, memo_space_for(robot)) as client:
        line = MemoSource(robot, client, entry="line")
        line.begin(start)
        line.move(start, a)
        line.move(a, start)        # a hit: the robot stays at a
        line.move(start, b)        # a -> b passes a corner only: straight in
        assert line.flush()
    assert line.totals.sync_moves == 0 and line.totals.physical_moves == 3
    assert robot.moves[-1] == (a, b)


def test_a_step_entry_steps_in_from_a_known_neighbour(session: Any) -> None:
    robot = WatchedArm()
    start = robot.world.start
    a, b = (start[0] + 1, start[1], start[2]), (start[0], start[1] + 1, start[2])
    with MemoClient(session, memo_space_for(robot)) as client:
        step = MemoSource(robot, client)
        assert step.entry == "step"
        step.begin(start)
        step.move(start, a)
        step.move(a, start)
        step.move(start, b)        # only start, next to b, is known: back there, then the step
        assert step.flush()
    assert step.totals.sync_moves == 1 and robot.moves[-2:] == [(a, start), (start, b)]


def test_an_unknown_entry_is_refused(session: Any) -> None:
    robot = WatchedArm()
    with MemoClient(session, memo_space_for(robot)) as client, \
            pytest.raises(ValueError, match="step, line"):
        MemoSource(robot, client, entry="jump")


def _walked(robot: WatchedArm, client: MemoClient) -> MemoSource:
    """A source whose robot has run 30 random programs, the last evaluation still open."""
    robot.client = client
    source = MemoSource(robot, client, RobotClock())
    for program in _programs(30, seed=5):
        evaluate(program, source, robot.world.start, 60)
    return source


def test_a_retreat_goes_home_the_way_the_robot_came(session: Any) -> None:
    """With no known-free path on, the robot goes back along its own moves (every segment
    checked against the truth by WatchedArm), loops cut out, and ends at the start."""
    robot = WatchedArm()
    with MemoClient(session, memo_space_for(robot)) as client:
        source = _walked(robot, client)
        source.abort_evaluation()
        away = robot.config
        visited = {c for move in robot.moves for c in move}
        before = len(robot.moves)
        source.retreat()
    assert away != robot.world.start  # the programs left the robot elsewhere
    assert robot.config == robot.world.start
    assert source.retreats == 1
    assert source.retreat_moves == len(robot.moves) - before <= len(visited)
    assert not any(robot.geometry.observe(c).hit for _, c in robot.moves[before:])


def test_a_retreat_that_does_not_arrive_stops_with_a_clear_error(session: Any) -> None:
    class Stuck(WatchedArm):
        """Arrives nowhere once it is told to stop moving."""

        frozen = False

        def move_to(self, config: Config) -> ArmObservation:
            if self.frozen:
                return self.sense()
            return super().move_to(config)

    robot = Stuck()
    start = robot.world.start
    a = (start[0] + 1, start[1], start[2])
    b = (a[0] + 1, a[1], a[2])
    with MemoClient(session, memo_space_for(robot)) as client:
        source = MemoSource(robot, client)
        source.begin(start)
        source.move(start, a)
        source.move(a, b)
        source.abort_evaluation()
        robot.frozen = True
        with pytest.raises(RobotStateError, match="no known-free way home from"):
            source.retreat()
    assert robot.config == b and source.retreats == 0


def _observe_around(client: MemoClient, robot: SimArm, path: list[Config]) -> None:
    """Record the truth of every configuration one step of any joints away from ``path``."""
    near = {tuple(int(np.clip(c + d - 1, 0, 59)) for c, d in zip(config, delta, strict=True))
            for config in path for delta in np.ndindex(3, 3, 3)}
    observations = []
    for key in near:
        obs = robot.geometry.observe(key)
        observations.append(client.new_observation(
            key=key, points=obs.points, hit=obs.hit, see=obs.see, distance=obs.distance,
            robot="surveyor", physical=False))
    client.record_many(observations)
    assert client.flush()
    client.refresh()


def test_a_retreat_step_that_collides_this_time_is_planned_around(session: Any) -> None:
    """Backlash and noise make a configuration at an obstacle's edge look colliding on the way
    back although it was free on the way out: the robot, moved back by the robot interface,
    plans its way home again through what the memo knows free, without that configuration."""

    class Backlash(WatchedArm):
        flaky: Config | None = None

        def move_to(self, config: Config) -> ArmObservation:
            if config == self.flaky:
                self.flaky = None
                self.moves.append((self.config, config))
                return replace(self.geometry.observe(config), hit=True)  # and stays here
            return super().move_to(config)

    robot = Backlash()
    with MemoClient(session, memo_space_for(robot)) as client:
        source = _walked(robot, client)
        source.end_evaluation()
        assert client.flush()
        way = source._trail.way_back()
        assert len(way) >= 2
        _observe_around(client, robot, source._trail.path)  # what a longer run would know
        robot.flaky = way[0]  # the first step home collides this time
        before = len(robot.moves)
        source.retreat()
    assert robot.config == robot.world.start and source.retreats == 1
    home = [c for _, c in robot.moves[before + 1:]]
    assert way[0] not in home  # planned around it
    assert not any(robot.geometry.observe(c).hit for c in home)
