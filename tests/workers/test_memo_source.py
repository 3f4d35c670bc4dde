"""On-line evaluation through the memo: virtual hits, physical misses, sync moves, exact stats."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from coordinator import grow
from memo_store import MemoClient, MemoError, MemoService, MemoStorage, query_stats, segment_cells
from robot_agents import ArmObservation, Config, RobotInfo, RobotStateError, SimArm, parse_world
from schemas import REACHING, Program, free_endpoint, open_session
from workers import MemoSource, RobotClock, evaluate, memo_space_for

pytestmark = pytest.mark.integration

OPEN = """format 1
image 320 240
base 160 228
target 234.9 120.1 5
start 30 30 30
steps 60
"""
BLOCK = OPEN.replace("start 30 30 30", "start 22 30 30") + "obstacle 150 40 172 85\n"
"""A block above the shoulder, the target to its right and the arm starting left of it:
stretched out the arm cannot swing over, bent it can."""


class RecordingArm(SimArm):
    """The ideal arm, logging every motion and checking it against the world's truth: a move
    never passes through a colliding configuration on its way (its target may collide, which
    is how a miss learns of an obstacle, but only on a single servo step)."""

    def __init__(self, world_text: str, robot_id: str, physical: bool = False) -> None:
        super().__init__(parse_world(world_text, name="T"), robot_id=robot_id)
        self.physical = physical
        self.motions: list[tuple[str, Config]] = []

    def describe(self) -> RobotInfo:
        info = super().describe()
        return RobotInfo(**{**info.__dict__, "physical": self.physical})

    def reset(self) -> ArmObservation:
        self.motions.append(("reset", self.world.start))
        return super().reset()

    def move_to(self, config: Config) -> ArmObservation:
        here = self.config
        cells = segment_cells(here, config)
        assert not any(self.geometry.observe(c).hit for c in cells[:-1]), (here, config)
        single_step = sum(abs(a - b) for a, b in zip(here, config, strict=True)) == 1
        obs = super().move_to(config)
        assert single_step or not obs.hit, f"a sync move {here} -> {config} collided"
        self.motions.append(("move", config))
        return obs

    def sense(self) -> ArmObservation:
        self.motions.append(("sense", self.config))
        return super().sense()


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = free_endpoint()
    with open_session("router", listen=[endpoint]):
        yield endpoint


@pytest.fixture
def store(router: str, tmp_path: Path) -> Iterator[Any]:
    with open_session("client", connect=[router]) as session:
        storage = MemoStorage(tmp_path / "memo.db")
        with MemoService(session, storage):
            yield session
        storage.close()


@pytest.fixture
def session(router: str, store: Any) -> Iterator[Any]:
    with open_session("client", connect=[router]) as client:
        yield client


def test_a_scripted_sequence_is_counted_exactly(session: Any) -> None:
    robot = RecordingArm(OPEN, "arm-1")
    start, a, b, c = (30, 30, 30), (31, 30, 30), (30, 31, 30), (31, 30, 31)
    with MemoClient(session, memo_space_for(robot)) as client:
        source = MemoSource(robot, client, RobotClock(move_s=1.0, sync_move_s=0.5))
        source.begin(start)        # miss: the robot homes to the start      (physical 1)
        source.move(start, a)      # miss: the robot is there already         (physical 2)
        source.move(a, start)      # hit                                      (virtual 1)
        source.move(start, b)      # miss: sync a -> start, then the step     (sync 1, physical 3)
        source.begin(start)        # hit                                      (virtual 2)
        hit = source.move(start, a)  # hit                                    (virtual 3)
        source.move(a, c)          # miss: the robot is at b: sync b -> a     (sync 2, physical 4)
        assert source.flush() is True
        assert hit == robot.geometry.observe(a)  # the memo returns what was observed
    assert robot.motions == [("reset", start), ("move", a), ("move", start), ("move", b),
                             ("move", a), ("move", c)]
    assert [(e.lookups, e.misses, e.sync_moves) for e in source.history] == [(4, 3, 1),
                                                                             (3, 1, 1)]
    stats = query_stats(session)["spaces"][client.spec.name]
    expected = {"lookups": 7, "hits": 3, "misses": 4, "physical_moves": 4, "virtual_moves": 3,
                "sync_moves": 2, "robot_time_s": 4 * 1.0 + 2 * 0.5,
                "estimated_time_without_memo_s": 7 * 1.0, "entries": 4, "observations": 6}
    assert {key: stats[key] for key in expected} == expected
    assert stats["recall"] == 3 / 7 and stats["memory_used"] == 4 / 60 ** 3
    assert stats["speedup"] == 7.0 / (5.0 + stats["compute_s"])


def test_a_second_robot_reuses_the_first_ones_motions(router: str, session: Any) -> None:
    program = Program.from_text("(IF-AND Closer See (IF HitPT Em Sp) (IF-NOT HitNT Wm Ep))")
    first, second = RecordingArm(OPEN, "arm-1"), RecordingArm(OPEN, "arm-2")
    with open_session("client", connect=[router]) as other, \
            MemoClient(session, memo_space_for(first)) as c1, \
            MemoClient(other, memo_space_for(second)) as c2:
        s1, s2 = MemoSource(first, c1), MemoSource(second, c2)
        outcome = evaluate(program, s1, first.world.start, 60)
        assert s1.flush() and s1.totals.physical_moves > 1
        again = evaluate(program, s2, second.world.start, 60)
        s2.flush()
    assert again == outcome
    assert s2.totals.misses == 0 and s2.totals.hits == s1.totals.lookups
    assert second.motions == []
    with pytest.raises(RobotStateError):
        _ = second.config  # never even homed


def test_sync_moves_never_pass_a_configuration_known_to_collide(session: Any) -> None:
    robot = RecordingArm(BLOCK, "arm-1")
    rng = np.random.default_rng(5)
    with MemoClient(session, memo_space_for(robot)) as client:
        source = MemoSource(robot, client)
        for _ in range(30):
            program = grow(REACHING, 5, rng, root_function=True)
            evaluate(program, source, robot.world.start, 60)
        source.flush()
    totals = source.totals
    assert totals.sync_moves > 5 and totals.hits > 0  # the run did exercise syncs
    assert totals.physical_moves == totals.misses
    assert len(robot.motions) == totals.physical_moves + totals.sync_moves
    collisions = [c for kind, c in robot.motions if kind == "move"
                  and robot.geometry.observe(c).hit]
    assert collisions, "the programs should have bumped into the block or the image border"


def test_simulated_robots_never_answer_a_physical_space(router: str, session: Any) -> None:
    sim, arm = RecordingArm(OPEN, "sim-1"), RecordingArm(OPEN, "arm-1", physical=True)
    assert memo_space_for(sim).name != memo_space_for(arm).name
    program = Program.from_text("(IF HitPT Ep Sp)")
    with open_session("client", connect=[router]) as other, \
            MemoClient(session, memo_space_for(sim)) as sim_client, \
            MemoClient(other, memo_space_for(arm)) as arm_client:
        simulated = MemoSource(sim, sim_client)
        evaluate(program, simulated, sim.world.start, 20)
        simulated.flush()
        physical = MemoSource(arm, arm_client)
        evaluate(program, physical, arm.world.start, 20)
        physical.flush()
        with pytest.raises(MemoError, match="holds physical observations"):
            MemoSource(sim, arm_client)
    assert physical.totals.hits == 0  # the simulator's motions were of no use to the arm
    assert physical.totals.misses == simulated.totals.misses


def test_the_clock_can_really_wait() -> None:
    clock = RobotClock(move_s=0.02, sync_move_s=0.01, real_time=True)
    clock.physical_move()
    clock.sync_move()
    assert clock.robot_time_s == pytest.approx(0.03) and clock.waited_s >= 0.03
    accounted = RobotClock()
    accounted.physical_move()
    assert accounted.robot_time_s == 1.0 and accounted.waited_s == 0.0


def test_move_before_begin_says_what_to_do(session: Any) -> None:
    robot = RecordingArm(OPEN, "arm-1")
    with MemoClient(session, memo_space_for(robot)) as client, \
            pytest.raises(RobotStateError, match="begin"):
        MemoSource(robot, client).move((30, 30, 30), (31, 30, 30))


