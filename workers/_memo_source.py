"""On-line evaluation through the shared memo: hits are virtual moves, misses move the robot.

:class:`MemoSource` is a :class:`workers.MotionSource` around any :class:`robot_agents.ArmRobot`
(on-line, a simulator counts as the robot). Every requested effect (each evaluation's start and
each move) is one look-up in the memo. A hit returns the remembered observation and the robot
stays where it is. A miss needs the robot in the configuration the memo does not know: it gets
next to it by position-controlled sync moves along straight joint-space segments through
configurations the memo knows to be free (:class:`memo_store.Roadmap`), never by a blind jump,
then makes the one physical move into it (see ``MEMO_ENTRIES``), and the observation goes to
the memo for every robot of the space.

The observations of one evaluation are staged and handed to the client only when the evaluation
ends normally (:meth:`MemoSource.end_evaluation`, or the next ``begin``); until then they answer
the evaluation's own look-ups and mark the configurations it found free for its sync moves.
:meth:`MemoSource.abort_evaluation` discards them with the evaluation's counts, so a job whose
robot failed leaves nothing in the memo (its observations are then lost, like the job).
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from memo_store import (
    Counters,
    Entry,
    MemoClient,
    MemoError,
    NoPathError,
    Observation,
    Roadmap,
    SpaceSpec,
)
from memo_store import space_name as _space_name
from robot_agents import (
    POSE_TOLERANCE_STEPS,
    ArmObservation,
    ArmRobot,
    Config,
    RobotStateError,
    seen_positions,
)
from schemas import TransportError

from ._clock import RobotClock

__all__ = ["MEMO_ENTRIES", "EvaluationMemo", "MemoSource", "memo_space_for"]

log = logging.getLogger("evofleet.worker")

MEMO_ENTRIES = ("step", "line")
"""How the physical move of a miss enters the configuration the memo does not know.

``step``: one servo step of one joint from a known-free neighbour (the program's own position
or another one nearer the robot), so the robot can collide only where a program's own step
would. ``line``: a straight joint-space move from wherever the robot sees the configuration
along known-free ones; the move meets an obstacle, if any, inside the unknown configuration's
own cell, but at the speed of the whole move. A configuration's observation does not depend on
where it was entered from, so neither needs the robot at the program's virtual position first.
"""


def memo_space_for(robot: ArmRobot) -> SpaceSpec:
    """The memo space of ``robot``: its model, its world (name and a digest of the geometry
    that shapes observations), its calibration class, simulated or physical."""
    info = robot.describe()
    w = robot.world
    geometry = repr((w.width, w.height, w.base, w.links, w.target, w.obstacles))
    world = f"{_name_part(info.world[:24])}-{_digest(geometry)}"
    name = _space_name(info.model, world, _name_part(info.calibration), info.physical)
    if len(name) > _MAX_SPACE_NAME:
        # a physical arm's calibration class is long: its digest keeps the name distinct
        name = _space_name(info.model, world, f"cal-{_digest(info.calibration)}",
                           info.physical)
    return SpaceSpec(name=name,
                     model=info.model, world=world, calibration=info.calibration,
                     physical=info.physical, dof=info.dof, positions=info.positions,
                     marks=info.dof + 1)


_MAX_SPACE_NAME = 64


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def _name_part(text: str) -> str:
    """``text`` with every character a space name does not allow replaced by ``_``."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", text)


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


class _Staged:
    """The running evaluation's observations, not yet handed to the client."""

    def __init__(self) -> None:
        self.observations: list[Observation] = []
        self.effects: dict[Config, ArmObservation] = {}
        """The first observation of each configuration: its effect, as in the client's cache."""
        self.free: set[Config] = set()
        """Configurations this evaluation saw free more often than colliding."""
        self.blocked: set[Config] = set()
        """Configurations this evaluation saw colliding at least as often as free (a tie is a
        collision, as the store counts it)."""
        self._seen: dict[Config, tuple[int, int]] = {}

    def add(self, obs: ArmObservation, observation: Observation) -> None:
        self.observations.append(observation)
        config = obs.config
        self.effects.setdefault(config, obs)
        hits, count = self._seen.get(config, (0, 0))
        hits, count = hits + int(obs.hit), count + 1
        self._seen[config] = (hits, count)
        if 2 * hits >= count:
            self.free.discard(config)
            self.blocked.add(config)
        else:
            self.blocked.discard(config)
            self.free.add(config)

    def clear(self) -> None:
        self.observations.clear()
        self.effects.clear()
        self.free.clear()
        self.blocked.clear()
        self._seen.clear()


class _Trail:
    """Where the robot has stood since it was last sent to its start: a simple path (a loop
    is cut out when the robot comes back to a configuration), each step a move the robot made
    without collision, so the path run backwards is a way home that needs no map."""

    def __init__(self) -> None:
        self.path: list[Config] = []
        self._index: dict[Config, int] = {}

    def restart(self, config: Config) -> None:
        self.path = [config]
        self._index = {config: 0}

    def arrive(self, config: Config) -> None:
        if not self.path:
            return  # where the robot came from is unknown: no way back through it
        seen = self._index.get(config)
        if seen is None:
            self._index[config] = len(self.path)
            self.path.append(config)
            return
        for dropped in self.path[seen + 1:]:
            del self._index[dropped]
        del self.path[seen + 1:]

    def __contains__(self, config: Config) -> bool:
        return config in self._index

    def way_back(self) -> list[Config]:
        """Waypoints from the robot's configuration (excluded) back to the start (included)."""
        return self.path[-2::-1]


class MemoSource:
    """A motion source that asks the memo first and moves ``robot`` only on a miss.

    Every evaluation starts with :meth:`begin`; :meth:`end_evaluation` (or the next
    ``begin``) closes it, returns its :class:`EvaluationMemo` and hands its counts to the
    client, which reports them to the store every ``report_every`` evaluations.
    """

    def __init__(self, robot: ArmRobot, client: MemoClient, clock: RobotClock | None = None,
                 *, record_sync: bool = True, max_replans: int = 3, report_every: int = 1,
                 history: int = 100_000, entry: str = "step") -> None:
        if entry not in MEMO_ENTRIES:
            raise ValueError(f"entry is {entry!r}; use one of {', '.join(MEMO_ENTRIES)}")
        self.robot = robot
        self.client = client
        self.clock = clock or RobotClock()
        self.record_sync = record_sync
        """Also send the observations of sync moves to the memo (more samples per key)."""
        self.max_replans = max_replans
        """Plans tried again when the robot did not arrive where a sync move should take it."""
        self.report_every = report_every
        """Report the counts to the store after this many evaluations (and on flush)."""
        self.entry = entry
        """How a miss's physical move enters the unknown configuration (see ``MEMO_ENTRIES``)."""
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
        self._staged = _Staged()
        self._known_free: np.ndarray | None = None
        self.aborted = 0
        """Evaluations discarded by :meth:`abort_evaluation`."""
        self.discarded_observations = 0
        """Observations of discarded evaluations, never handed to the memo."""
        self.retreats = 0
        """Times :meth:`retreat` took the robot back to its start."""
        self.retreat_moves = 0
        """Robot moves made by :meth:`retreat`."""
        self._trail = _Trail()
        self._offsets: tuple[float, ...] = (0.0, 0.0, 0.0)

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
        """Close the running evaluation, hand its observations and counts to the client;
        None if none ran."""
        tally = self._tally
        if tally is None:
            return None
        self._tally = None
        observations = list(self._staged.observations)
        self._staged.clear()
        self.client.record_many(observations)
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

    def abort_evaluation(self) -> EvaluationMemo | None:
        """Discard the running evaluation (its robot failed): none of its observations reach
        the memo and none of its counts are reported. Returns what was discarded, or None if
        no evaluation ran."""
        tally = self._tally
        if tally is None:
            return None
        self._tally = None
        self.aborted += 1
        self.discarded_observations += len(self._staged.observations)
        self._staged.clear()
        self._extra_compute = 0.0
        return self._summary(tally)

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
        entry = self.client.peek(target)
        staged = self._staged.effects.get(target) if entry is None else None
        if staged is not None:  # observed earlier in this evaluation
            tally.hits += 1
            tally.last = time.monotonic()
            return staged
        if entry is None:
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
        # an observation depends on the configuration alone: the robot need not be at
        # ``current`` first, only enter ``target`` along known-free configurations
        return self._observe_at(target)

    def _reach_start(self, start: Config) -> ArmObservation:
        here = self._position()
        if here is None:
            obs = self._reset_robot()
            if obs.config == start:
                return obs
            self._sync(obs)
            here = obs.config
        if here == start:
            return self.robot.sense()
        return self._observe_at(start)

    def _observe_at(self, goal: Config) -> ArmObservation:
        """Move the robot into the unknown ``goal`` and observe it: sync moves to where the
        :attr:`entry` move into ``goal`` can start, then that move."""
        self._sync_to(goal, enter=True)
        return self._drive(goal)

    # moving the robot -----------------------------------------------------------------------

    def _position(self) -> Config | None:
        try:
            return _config(self.robot.config)
        except RobotStateError:
            return None

    def _map(self) -> Roadmap:
        """The roadmap over what the memo knows free and what this evaluation found free."""
        known = self.client.free_grid()  # applies the events received since
        if self._known_free is None:
            self._known_free = known.copy()
        else:
            np.copyto(self._known_free, known)
        for config in self._staged.free:
            self._known_free[config] = True
        for config in self._staged.blocked:  # found colliding here, whatever the memo says
            self._known_free[config] = False
        if self._roadmap is None:
            self._roadmap = Roadmap(self._known_free)
        return self._roadmap

    def _sync_to(self, goal: Config, *, enter: bool = False) -> None:
        """Bring the robot to ``goal`` by sync moves through known-free configurations; with
        ``enter`` (``goal`` unknown) to where the last move of the plan, into ``goal``, starts.
        """
        refreshed = False
        # a reset and a refresh of the cache may each take a turn besides the replans
        for _ in range(self.max_replans + 3):
            here = self._position()
            if here is None:
                self._sync(self._reset_robot())
                continue
            if here == goal:
                return
            try:
                path = self._map().plan(here, goal, enter=enter,
                                        step_in=self.entry == "step")
            except NoPathError:
                if refreshed:
                    raise
                self._refresh()
                refreshed = True
                continue
            for w in path[:-1] if enter else path:
                waypoint = (w[0], w[1], w[2])
                obs = self._sync(self._drive(waypoint))
                if obs.hit or self._position() != waypoint:
                    break  # the robot did not get there: plan again from where it is
            else:
                return
        raise NoPathError(f"robot {self.info.robot_id} could not reach {list(goal)} from "
                          f"{self._position()}: the robot did not arrive where planned "
                          f"{self.max_replans + 1} times")

    def _drive(self, config: Config) -> ArmObservation:
        """Move the robot to ``config`` and keep the trail of where it stood."""
        obs = self.robot.move_to(config)
        here = self._position()
        if here is not None:
            self._trail.arrive(here)
        return obs

    def _reset_robot(self) -> ArmObservation:
        obs = self.robot.reset()
        self._trail.restart(_config(obs.config))
        # the fixed zero offsets, as the camera sees them at the start
        self._offsets = tuple(s - c for s, c in zip(seen_positions(obs.points), obs.config,
                                                     strict=True))
        return obs

    def retreat(self) -> None:
        """Take the robot back to where it was last reset (the world's start), used when no
        known-free path leads on (a straight move home could pass through an obstacle); call
        it only between evaluations.

        First the way it came, with its loops cut out, run backwards. Where a step of that way
        does not arrive (backlash and noise make a configuration at the edge of an obstacle or
        of the image look colliding this time; the robot then stands where it was), the way
        home is planned again, up to ``max_replans`` times: from where the camera sees the arm
        (its commanded configuration when every joint is within ``POSE_TOLERANCE_STEPS`` of
        it, the fixed offsets seen at the last reset taken out), through the configurations
        the memo and this way knew free, less those found colliding on the way. Raises
        :class:`RobotStateError` when no such way is left (the robot is left where it
        stopped)."""
        if not self._trail.path:
            # never reset by this source: the operator placed it; the start is all we know
            self._reset_robot()
            self.retreats += 1
            return
        here = self._position()
        if here is None:
            raise RobotStateError(f"robot {self.info.robot_id}: its configuration is unknown, "
                                  "no safe way home is known; move it clear and start the "
                                  "agent again")
        blocked: set[Config] = set()
        way = self._way_home(here, blocked)
        for _ in range(self.max_replans + 1):
            for waypoint in way:
                obs = self._drive(waypoint)
                self.retreat_moves += 1
                self.clock.sync_move()
                if obs.hit or self._position() != waypoint:
                    blocked.add(waypoint)
                    break
            else:
                self.retreats += 1
                return
            way = self._way_home(self._seen_position(), blocked)
        raise RobotStateError(
            f"robot {self.info.robot_id} did not get home: {len(blocked)} configuration(s) "
            f"on its way ({', '.join(str(list(c)) for c in sorted(blocked))}) collided "
            f"when it came back to them; stopped at {self._position()}; move it clear and "
            "start the agent again")

    def _way_home(self, here: Config, blocked: set[Config]) -> list[Config]:
        """Waypoints from ``here`` to the start: the trail backwards when ``here`` is on it
        and none of it is ``blocked``, else a plan over the known-free configurations."""
        start = self._trail.path[0]
        if here in self._trail and not blocked:
            self._trail.arrive(here)  # cuts off anything after ``here``
            return self._trail.way_back()
        roadmap = self._map()
        known = roadmap.free
        for config in self._trail.path:  # each seen free by this robot on the way out
            known[config] = True
        for config in blocked:
            known[config] = False
        try:
            return [(w[0], w[1], w[2]) for w in roadmap.plan(here, start)]
        except NoPathError as exc:
            raise RobotStateError(
                f"robot {self.info.robot_id} found no known-free way home from {list(here)} "
                f"({exc}); stopped there; move it clear and start the agent again") from exc

    def _seen_position(self) -> Config:
        """Where the robot stands: its commanded configuration, or where the camera sees it
        when a joint is off that by more than the normal pose error."""
        here = self._position()
        if here is None:
            raise RobotStateError(f"robot {self.info.robot_id}: its configuration is unknown")
        obs = self.robot.sense()
        seen = [p - o for p, o in zip(seen_positions(obs.points), self._offsets, strict=True)]
        if all(abs(s - h) <= POSE_TOLERANCE_STEPS for s, h in zip(seen, here, strict=True)):
            return here
        top = self.info.positions - 1
        where = tuple(min(top, max(0, round(s))) for s in seen)
        log.warning("robot %s: commanded to %s, seen at %s; planning from there",
                    self.info.robot_id, list(here), list(where))
        return (where[0], where[1], where[2])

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
        """Stage ``obs``: it reaches the memo when the evaluation ends normally."""
        self._staged.add(obs, self.client.new_observation(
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

