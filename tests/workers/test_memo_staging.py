"""An evaluation's observations reach the memo only when it ends normally; a failed one leaves
nothing (real store over zenoh on loopback)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from memo_store import MemoClient, MemoService, MemoStorage, Roadmap, query_stats
from robot_agents import ArmObservation, Config, RobotInfo, RobotIOError, SimArm, parse_world
from schemas import Job, JobBatch, Program, free_endpoint, open_session
from workers import EvaluationFailed, MemoBackend, MemoSource, RobotClock, memo_space_for

pytestmark = pytest.mark.integration

WORLD = """format 1
image 320 240
base 160 228
target 234.9 120.1 5
start 30 30 30
steps 40
"""
WALK = Program.from_text("(IF-NOT HitPT Sp Em)")
"""Turns the shoulder clockwise step by step: a new configuration at every move."""
WALK_BACK = Program.from_text("(IF-NOT HitNT Sm Ep)")
"""The same the other way round."""


class Arm(SimArm):
    """The ideal arm posing as a physical one, whose port can be made to vanish."""

    def __init__(self, robot_id: str, fail_after: int | None = None) -> None:
        super().__init__(parse_world(WORLD, name="T"), robot_id=robot_id)
        self.fail_after = fail_after
        self.moves = 0
        self.stops = 0

    def describe(self) -> RobotInfo:
        return RobotInfo(**{**super().describe().__dict__, "physical": True,
                            "calibration": f"test-{self.robot_id}"})

    def move_to(self, config: Config) -> ArmObservation:
        if self.fail_after is not None and self.moves >= self.fail_after:
            raise RobotIOError("SSC-32 on /dev/ttyUSB0: write failed; the controller may be "
                               "unplugged")
        self.moves += 1
        return super().move_to(config)

    def stop(self) -> None:
        self.stops += 1


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = free_endpoint()
    with open_session("router", listen=[endpoint]):
        yield endpoint


@pytest.fixture
def session(router: str, tmp_path: Path) -> Iterator[Any]:
    with open_session("client", connect=[router]) as store_session, \
            open_session("client", connect=[router]) as client:
        storage = MemoStorage(tmp_path / "memo.db")
        with MemoService(store_session, storage):
            yield client
        storage.close()


def batch(*programs: Program) -> JobBatch:
    return JobBatch(run="r", task="reaching", env="T", world=WORLD, budget=40, lease_s=30.0,
                    jobs=tuple(Job(f"r.{i}", p.tokens) for i, p in enumerate(programs)))


def stats_of(session: Any, space: str) -> dict[str, Any]:
    return dict(query_stats(session)["spaces"].get(space, {"observations": 0, "lookups": 0}))


def test_observations_reach_the_store_when_the_evaluation_ends(session: Any) -> None:
    robot = Arm("arm-1")
    with MemoClient(session, memo_space_for(robot)) as client:
        source = MemoSource(robot, client)
        here = source.begin(robot.world.start).config
        for _ in range(5):
            here = source.move(here, (here[0] + 1, here[1], here[2])).config
        assert source.evaluation.physical_moves == 6
        assert stats_of(session, client.spec.name)["observations"] == 0  # staged only
        again = source.move(here, (here[0] - 1, here[1], here[2]))  # seen in this evaluation
        assert source.evaluation.hits == 1 and source.evaluation.physical_moves == 6
        assert again == robot.geometry.observe(again.config)
        source.end_evaluation()
        stats = stats_of(session, client.spec.name)
    assert stats["observations"] == 6 and stats["entries"] == 6 and stats["lookups"] == 7


def test_a_failed_job_leaves_nothing_in_the_memo(session: Any, tmp_path: Path) -> None:
    robot = Arm("arm-1", fail_after=None)
    backend = MemoBackend(session, lambda world: robot, journal_dir=tmp_path / "journal")
    jobs = batch(WALK, WALK_BACK)
    first = backend.evaluate(jobs, jobs.jobs[0])
    assert first.moves > 0
    space = backend.space
    committed = stats_of(session, space)
    robot.fail_after = robot.moves + 3  # the port vanishes three moves into the next job
    with pytest.raises(EvaluationFailed, match=r"failed during job r\.1") as failure:
        backend.evaluate(jobs, jobs.jobs[1])
    assert failure.value.fatal and robot.stops >= 1
    source = backend.sources()[0]
    assert source.aborted == 1 and source.discarded_observations >= 3
    backend.close()
    after = stats_of(session, space)
    assert after["observations"] == committed["observations"]
    assert after["lookups"] == committed["lookups"] and after["entries"] == committed["entries"]


def test_robots_given_one_space_name_share_it(session: Any, tmp_path: Path) -> None:
    first, second = Arm("arm-1"), Arm("arm-2")  # different calibration classes
    jobs = batch(WALK)
    a = MemoBackend(session, lambda world: first, space="lab-arms",
                    clock=RobotClock(move_s=1.0))
    b = MemoBackend(session, lambda world: second, space="lab-arms")
    done = a.evaluate(jobs, jobs.jobs[0])
    again = b.evaluate(jobs, jobs.jobs[0])
    assert a.space == b.space == "lab-arms"
    assert again.fitness == done.fitness and second.moves == 0  # every look-up a hit
    a.close()
    b.close()
    assert stats_of(session, "lab-arms")["physical"] is True


def test_no_known_free_path_hands_the_job_back_and_retreats_the_way_it_came(
        session: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    robot = Arm("arm-1")
    backend = MemoBackend(session, lambda world: robot)
    jobs = batch(WALK, WALK_BACK)
    backend.evaluate(jobs, jobs.jobs[0])
    walked = robot.config
    committed = stats_of(session, backend.space)
    (source,) = backend.sources()
    nothing_free = Roadmap(np.zeros((60, 60, 60), dtype=bool))
    monkeypatch.setattr(source, "_map", lambda: nothing_free)  # the memo knows no way on
    with pytest.raises(EvaluationFailed, match=r"could not follow job r\.1") as failure:
        backend.evaluate(jobs, jobs.jobs[1])
    assert not failure.value.fatal  # the robot is fine: the worker goes on
    assert walked != robot.world.start and robot.config == robot.world.start
    steps_away = sum(abs(w - s) for w, s in zip(walked, robot.world.start, strict=True))
    assert source.retreat_moves == steps_away  # step by step back, as it came
    assert stats_of(session, backend.space)["lookups"] == committed["lookups"]
    monkeypatch.undo()
    again = backend.evaluate(jobs, jobs.jobs[1])  # from the start the program's path leads on
    assert again.moves > 0
    backend.close()


def test_a_robot_moved_off_its_way_is_stopped_not_sent_home(session: Any) -> None:
    """Where the robot stands is not on any way it was moved: a straight move home could pass
    through an obstacle, so it stays, stopped, and the worker gives the robot up."""
    robot = Arm("arm-1")
    backend = MemoBackend(session, lambda world: robot)
    jobs = batch(WALK, WALK_BACK)
    backend.evaluate(jobs, jobs.jobs[0])
    robot.move_to((20, 30, 30))  # moved by hand where the memo knows nothing around
    with pytest.raises(EvaluationFailed, match="no known-free way home") as failure:
        backend.evaluate(jobs, jobs.jobs[1])
    assert failure.value.fatal and robot.stops >= 1
    assert robot.config == (20, 30, 30)
    backend.close()


def test_closing_waits_for_a_store_that_comes_back(router: str, tmp_path: Path) -> None:
    """The run can end while the store restarts: the worker's last observations and counts
    still reach it before the worker lets go."""
    robot = Arm("arm-1")
    jobs = batch(WALK, WALK_BACK)
    db = tmp_path / "memo.db"
    with open_session("client", connect=[router]) as store_session, \
            open_session("client", connect=[router]) as client:
        storage = MemoStorage(db)
        service = MemoService(store_session, storage).start()
        backend = MemoBackend(client, lambda world: robot, journal_dir=tmp_path / "journal",
                              drain_s=30.0)
        backend.evaluate(jobs, jobs.jobs[0])
        service.close()
        storage.close()  # the store is gone
        backend.evaluate(jobs, jobs.jobs[1])  # its observations wait in the journal
        restarted: list[MemoService] = []

        def restart() -> None:
            time.sleep(1.5)
            restarted.append(MemoService(store_session, MemoStorage(db)).start())

        thread = threading.Thread(target=restart)
        thread.start()
        backend.close()
        thread.join()
        totals = query_stats(client)["totals"]
        restarted[0].close()
        restarted[0].storage.close()
    assert totals["observations"] == totals["physical_moves"] + totals["sync_moves"] > 0
    assert totals["physical_moves"] >= robot.moves - totals["sync_moves"] > 0
