"""On-line evaluation through the shared memo: hits are virtual moves, misses move the robot.

:class:`MemoSource` is a :class:`workers.MotionSource` around any :class:`robot_agents.ArmRobot`
(on-line, a simulator counts as the robot). Every requested effect (each evaluation's start and
each move) is one look-up in the memo. A hit returns the remembered observation and the robot
stays where it is. A miss needs the robot where the program virtually is: it gets there by
position-controlled sync moves along straight joint-space segments through configurations the
memo knows to be free (:class:`memo_store.Roadmap`), never by a blind jump, then makes the one
physical move and the observation goes to the memo for every robot of the space.
"""

from __future__ import annotations

import contextlib
import hashlib
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from memo_store import Counters, Entry, MemoClient, MemoError, NoPathError, Roadmap, SpaceSpec
from memo_store import space_name as _space_name
from robot_agents import ArmObservation, ArmRobot, Config, RobotStateError
from schemas import TransportError

from ._clock import RobotClock

__all__ = ["EvaluationMemo", "MemoSource", "memo_space_for"]


def memo_space_for(robot: ArmRobot) -> SpaceSpec:
    """The memo space of ``robot``: its model, its world (name and a digest of the geometry
    that shapes observations), its calibration class, simulated or physical."""
    info = robot.describe()
    w = robot.world
    geometry = repr((w.width, w.height, w.base, w.links, w.target, w.obstacles))
    world = f"{info.world[:24]}-{hashlib.sha256(geometry.encode()).hexdigest()[:8]}"
    return SpaceSpec(name=_space_name(info.model, world, info.calibration, info.physical),
                     model=info.model, world=world, calibration=info.calibration,
                     physical=info.physical, dof=info.dof, positions=info.positions,
                     marks=info.dof + 1)


@dataclass(frozen=True)
class EvaluationMemo:
    """How one evaluation used the memo (seed 000 Table 6 counts its misses)."""

    lookups: int = 0
    """Requested effects: the start and every move."""
    hits: int = 0
    """Look-ups the memo answered."""
    misses: int = 0
    """Look-ups of configurations the memo did not know."""
    physical_moves: int = 0
    """Robot moves that observed an unknown configuration."""
    sync_moves: int = 0
    """Robot moves to where the program virtually was."""
    robot_time_s: float = 0.0
    """Robot time of this evaluation, s."""
    compute_s: float = 0.0
    """Wall time of this evaluation outside robot motion, s."""


@dataclass
class _Tally:
    lookups: int = 0
    hits: int = 0
    misses: int = 0
    physical_moves: int = 0
    sync_moves: int = 0
    robot_time_s: float = 0.0
    estimated_s: float = 0.0
    started: float = field(default_factory=time.monotonic)
    last: float = field(default_factory=time.monotonic)
    waited_at_start: float = 0.0


class MemoSource:
    """A motion source that asks the memo first and moves ``robot`` only on a miss.

    Every evaluation starts with :meth:`begin`; :meth:`end_evaluation` (or the next
    ``begin``) closes it, returns its :class:`EvaluationMemo` and hands its counts to the
    client, which reports them to the store every ``report_every`` evaluations.
    """

    def __init__(self, robot: ArmRobot, client: MemoClient, clock: RobotClock | None = None,
                 *, record_sync: bool = True, max_replans: int = 3, report_every: int = 1,
                 history: int = 100_000) -> None:
        self.robot = robot
        self.client = client
        self.clock = clock or RobotClock()
        self.record_sync = record_sync
        """Also send the observations of sync moves to the memo (more samples per key)."""
        self.max_replans = max_replans
        """Plans tried again when the robot did not arrive where a sync move should take it."""
        self.report_every = report_every
        """Report the counts to the store after this many evaluations (and on flush)."""
        self.info = robot.describe()
        if self.info.physical != client.spec.physical:
            kinds = ("simulated", "physical")
            raise MemoError(f"robot {self.info.robot_id} is {kinds[self.info.physical]} but "
                            f"the memo space {client.spec.name!r} holds "
                            f"{kinds[client.spec.physical]} observations; give the robot the "
                            "client of its own space, memo_space_for(robot)")
        self.totals = Counters()
        """Everything counted so far by this source."""
        self.history: list[EvaluationMemo] = []
        """Finished evaluations, oldest first (the latest ``history`` ones)."""
        self._history_limit = history
        self._roadmap: Roadmap | None = None
        self._extra_compute = 0.0
        self._tally: _Tally | None = None
        self._finished = 0

    # the MotionSource protocol ------------------------------------------------------------

    def begin(self, start: Config) -> ArmObservation:
        self.end_evaluation()
        self._tally = _Tally(waited_at_start=self.clock.waited_s)
        return self._request(None, _config(start))

    def move(self, current: Config, target: Config) -> ArmObservation:
        if self._tally is None:
            raise RobotStateError("MemoSource.move before begin(): start each evaluation "
                                  "with begin(start)")
        return self._request(_config(current), _config(target))

    # evaluations and counters ---------------------------------------------------------------

    @property
    def evaluation(self) -> EvaluationMemo:
        """The running (or last finished) evaluation's memo use so far."""
        if self._tally is None:
            return self.history[-1] if self.history else EvaluationMemo()
        return self._summary(self._tally)

    def end_evaluation(self) -> EvaluationMemo | None:
        """Close the running evaluation, hand its counts to the client; None if none ran."""
        tally = self._tally
        if tally is None:
            return None
        self._tally = None
        summary = self._summary(tally)
        delta = Counters(lookups=tally.lookups, hits=tally.hits, misses=tally.misses,
                         physical_moves=tally.physical_moves, virtual_moves=tally.hits,
                         sync_moves=tally.sync_moves, robot_time_s=tally.robot_time_s,
                         estimated_time_without_memo_s=tally.estimated_s,
                         compute_s=summary.compute_s + self._extra_compute)
        self._extra_compute = 0.0
        self.totals = self.totals + delta
        self.client.count(delta)
        self.history.append(summary)
        del self.history[:-self._history_limit]
        self._finished += 1
        if self._finished % self.report_every == 0:
            self.client.flush(retry=False)
        return summary

    def add_compute_time(self, seconds: float) -> None:
        """Count wall time spent for the robot's evaluations outside this source (breeding,
        messaging) as compute time too."""
        self._extra_compute += max(0.0, seconds)

    def flush(self) -> bool:
        """End the running evaluation and send counts and observations; True when the store
        acknowledged everything."""
        self.end_evaluation()
        return self.client.flush()

    def _summary(self, tally: _Tally) -> EvaluationMemo:
        waited = self.clock.waited_s - tally.waited_at_start
        return EvaluationMemo(lookups=tally.lookups, hits=tally.hits, misses=tally.misses,
                              physical_moves=tally.physical_moves, sync_moves=tally.sync_moves,
                              robot_time_s=tally.robot_time_s,
                              compute_s=max(0.0, tally.last - tally.started - waited))

    # one requested effect -----------------------------------------------------------------

    def _request(self, current: Config | None, target: Config) -> ArmObservation:
        tally = self._tally
        assert tally is not None
        tally.lookups += 1
        tally.estimated_s += self.clock.move_s
        entry = self.client.get(target)
        if entry is not None:
            tally.hits += 1
            tally.last = time.monotonic()
            return _as_observation(entry)
        tally.misses += 1
        obs = self._reach_start(target) if current is None else self._step(current, target)
        self._physical(obs)
        tally.last = time.monotonic()
        return obs

    def _step(self, current: Config, target: Config) -> ArmObservation:
        self._sync_to(current)
        return self.robot.move_to(target)

    def _reach_start(self, start: Config) -> ArmObservation:
        here = self._position()
        if here is None:
            obs = self.robot.reset()
            if obs.config == start:
                return obs
            self._sync(obs)
            here = obs.config
        if here == start:
            return self.robot.sense()
        self._sync_to(self._entrance(start))
        return self.robot.move_to(start)

    def _entrance(self, goal: Config) -> Config:
        """A known-free configuration one joint step from ``goal``, nearest the robot."""
        roadmap = self._map()
        here = self._position()
        candidates: list[Config] = []
        for joint in range(len(goal)):
            for step in (-1, 1):
                near = list(goal)
                near[joint] += step
                if roadmap.is_free(near):
                    candidates.append((near[0], near[1], near[2]))
        if not candidates:
            raise NoPathError(f"the memo knows no free configuration next to {list(goal)}; "
                              "reset the robot there by hand")
        if here is None:
            return candidates[0]
        return min(candidates, key=lambda c: sum(abs(a - b) for a, b in zip(c, here,
                                                                              strict=True)))

    # moving the robot -----------------------------------------------------------------------

    def _position(self) -> Config | None:
        try:
            return _config(self.robot.config)
        except RobotStateError:
            return None

    def _map(self) -> Roadmap:
        if self._roadmap is None:
            self._roadmap = Roadmap(self.client.free_grid())
        else:
            self.client.free_grid()  # applies the events received since
        return self._roadmap

    def _sync_to(self, goal: Config) -> None:
        """Bring the robot to ``goal`` by sync moves through known-free configurations."""
        refreshed = False
        # a reset and a refresh of the cache may each take a turn besides the replans
        for _ in range(self.max_replans + 3):
            here = self._position()
            if here is None:
                self._sync(self.robot.reset())
                continue
            if here == goal:
                return
            try:
                path = self._map().plan(here, goal)
            except NoPathError:
                if refreshed:
                    raise
                self._refresh()
                refreshed = True
                continue
            for w in path:
                waypoint = (w[0], w[1], w[2])
                obs = self._sync(self.robot.move_to(waypoint))
                if obs.hit or self._position() != waypoint:
                    break  # the robot did not get there: plan again from where it is
        raise NoPathError(f"robot {self.info.robot_id} could not reach {list(goal)} from "
                          f"{self._position()}: the robot did not arrive where planned "
                          f"{self.max_replans + 1} times")

    def _refresh(self) -> None:
        try:
            self.client.refresh()
        except MemoError as exc:
            raise NoPathError(f"no known-free path, and the memo store cannot be read to look "
                              f"for one: {exc}") from exc

    def _sync(self, obs: ArmObservation) -> ArmObservation:
        tally = self._tally
        assert tally is not None
        tally.sync_moves += 1
        tally.robot_time_s += self.clock.sync_move()
        if self.record_sync:
            self._record(obs)
        return obs

    def _physical(self, obs: ArmObservation) -> None:
        tally = self._tally
        assert tally is not None
        tally.physical_moves += 1
        tally.robot_time_s += self.clock.physical_move()
        self._record(obs)

    def _record(self, obs: ArmObservation) -> None:
        self.client.record(self.client.new_observation(
            key=obs.config, points=obs.points, hit=obs.hit, see=obs.see, distance=obs.distance,
            robot=self.info.robot_id, physical=self.info.physical))

    def close(self) -> None:
        """Flush what can be flushed; the client (and its journal) stays the caller's."""
        # on failure the client's journal keeps the observations for the next start
        with contextlib.suppress(MemoError, TransportError):
            self.flush()


def _config(values: Sequence[int]) -> Config:
    return (int(values[0]), int(values[1]), int(values[2]))


def _as_observation(entry: Entry) -> ArmObservation:
    key = entry.key
    return ArmObservation(config=(key[0], key[1], key[2]), points=entry.points, hit=entry.hit,
                          see=entry.see, distance=entry.distance)

