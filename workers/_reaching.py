"""The tree-program interpreter of the reaching task (seed 000, Tables 1 and 2, equation 1).

A program is compiled once into nested closures, then run from its root again and again
until the step budget (motor commands) is used up or the end effector is within
``SUCCESS_PX`` of the target. Function nodes are lazy: a child runs only when Table 2 says so.
Every motor command is one step, successful or not, so a program cannot stall the budget; a pass
that issues no motor command at all ends the evaluation (it would repeat forever).

Any :class:`MotionSource` is run through :class:`ArmBody`, one ``move`` per motor command. The
ideal simulator (a plain :class:`GeometrySource`) has a faster path with the same outcome: the
arm's state lives in closure variables, and since an observation there depends on the
configuration alone, the state at the start of a pass (configuration and the four flags)
determines the rest of the evaluation. When a pass starts from a state seen before, the arm is
in a cycle until the budget ends, so the remaining whole cycles are counted without being run.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Protocol

from robot_agents import (
    POSITIONS_PER_JOINT,
    ArmGeometry,
    ArmObservation,
    Config,
    config_index,
    index_config,
)
from schemas import Program

__all__ = [
    "ON_TARGET_PX",
    "SUCCESS_PX",
    "ArmBody",
    "Evaluation",
    "GeometrySource",
    "MotionSource",
    "compile_program",
    "evaluate",
    "fitness_of",
]

SUCCESS_PX = 2.0
"""An evaluation succeeds (fitness 1000) when the distance is at most this, px."""
ON_TARGET_PX = 3.0
"""The OnTarget terminal is true below this distance, px."""
MAX_FITNESS = 1000.0

Node = Callable[[], bool]


class MotionSource(Protocol):
    """Where an evaluation's observations come from: a simulator, a memo, a robot."""

    def begin(self, start: Config) -> ArmObservation:
        """Observation at the start configuration of an evaluation."""

    def move(self, current: Config, target: Config) -> ArmObservation:
        """Observation after moving from ``current`` to the adjacent ``target``."""


class GeometrySource:
    """The ideal simulator as a motion source: every observation comes from the model."""

    def __init__(self, geometry: ArmGeometry) -> None:
        self.geometry = geometry
        self.observe = geometry.observe
        # The fast path's terminals, made on first use, and the observe they were made for.
        self._runner: tuple[_Runner, Callable[[Config], ArmObservation]] | None = None
        self._in_use = threading.Lock()

    def begin(self, start: Config) -> ArmObservation:
        return self.observe(start)

    def move(self, current: Config, target: Config) -> ArmObservation:
        return self.observe(target)

    def _evaluate(self, program: Program, start: Config, budget: int,
                  trace: list[Config] | None) -> Evaluation:
        """The fast path of :func:`evaluate`, its terminals made once and reused."""
        if not self._in_use.acquire(blocking=False):  # another thread is evaluating here
            return self._new_runner()(program, start, budget, trace)
        try:
            if self._runner is None or self._runner[1] is not self.observe:
                self._runner = (self._new_runner(), self.observe)
            return self._runner[0](program, start, budget, trace)
        finally:
            self._in_use.release()

    def _new_runner(self) -> _Runner:
        # The cache may be read directly only while observations are the geometry's own.
        own = self.observe == self.geometry.observe and \
            type(self.geometry).observe is ArmGeometry.observe
        moves = _own_moves(self.geometry) if own else _observed_moves(self.observe)
        return _geometry_runner(self.observe, moves)


class _Finished(Exception):
    """Raised inside a pass when the budget is used up or the target is reached."""


def fitness_of(distance: float) -> float:
    """Equation 1 of seed 000."""
    return MAX_FITNESS if distance <= SUCCESS_PX else MAX_FITNESS - distance


class ArmBody:
    """The arm as the program sees it: state of the last move plus the sensing terminals."""

    def __init__(self, source: MotionSource, start: Config, budget: int) -> None:
        self.source = source
        self.obs = source.begin(start)
        self.config: list[int] = list(start)
        self.distance = self.obs.distance
        self.budget = budget
        self.steps = 0
        self.last_closer = False
        self.last_farther = False
        self.hit_plus = False
        self.hit_minus = False
        self.trace: list[Config] = []

    def motor(self, joint: int, delta: int) -> bool:
        """One motor command; True when the joint moved."""
        if self.steps >= self.budget or self.distance <= SUCCESS_PX:
            raise _Finished
        self.steps += 1
        current = tuple(self.config)  # any number of joints, not only the arm's three
        position = current[joint] + delta
        obs = None
        if 0 <= position < POSITIONS_PER_JOINT:
            target = (*current[:joint], position, *current[joint + 1:])
            obs = self.source.move(current, target)  # type: ignore[arg-type]
        hit = obs is not None and obs.hit
        if delta > 0:
            self.hit_plus = hit
        else:
            self.hit_minus = hit
        if obs is None or hit:
            self.last_closer = self.last_farther = False
            return False
        self.config = list(target)
        self.trace.append(obs.config)
        self.last_closer = obs.distance < self.distance
        self.last_farther = obs.distance > self.distance
        self.distance = obs.distance
        self.obs = obs
        return True

    def run(self, root: Node) -> None:
        """Run ``root`` from the top, pass after pass, until the budget is used, the target
        reached, or a pass makes no motor command (it would repeat forever)."""
        try:
            while self.distance > SUCCESS_PX:
                before = self.steps
                root()
                if self.steps == before:
                    break
        except _Finished:
            pass

    def terminals(self) -> dict[str, Node]:
        """Table 1 of seed 000 as zero-argument callables."""
        motor = self.motor
        return {
            "Sp": partial(motor, 0, 1), "Sm": partial(motor, 0, -1),
            "Ep": partial(motor, 1, 1), "Em": partial(motor, 1, -1),
            "Wp": partial(motor, 2, 1), "Wm": partial(motor, 2, -1),
            "Closer": lambda: self.last_closer,
            "Farther": lambda: self.last_farther,
            "HitPT": lambda: self.hit_plus,
            "HitNT": lambda: self.hit_minus,
            "OnTarget": lambda: self.distance < ON_TARGET_PX,
            "See": lambda: self.obs.see,
        }


def compile_program(program: Program, terminals: dict[str, Node]) -> Node:
    """Turn prefix tokens into one closure, built right to left with a stack.

    A function node of Table 2 is a lambda whose children are its default arguments: made
    inline, with no call of a factory, and its children read as locals when it runs. The top
    of the stack is the first argument (arguments are evaluated left to right).
    """
    stack: list[Node] = []
    push, pop = stack.append, stack.pop
    for token in reversed(program.tokens):
        node = terminals.get(token)
        if node is not None:
            push(node)
        elif token == "IF" or token == "IF-NOT":
            c, a, b = pop(), pop(), pop()
            if token == "IF":
                push(lambda c=c, a=a, b=b: a() if c() else b())  # type: ignore[misc]
            else:
                push(lambda c=c, a=a, b=b: b() if c() else a())  # type: ignore[misc]
        elif token == "IF-AND" or token == "IF-OR":
            c1, c2, a, b = pop(), pop(), pop(), pop()
            if token == "IF-AND":
                push(lambda c1=c1, c2=c2, a=a, b=b:  # type: ignore[misc]
                     a() if (c1() and c2()) else b())
            else:
                push(lambda c1=c1, c2=c2, a=a, b=b:  # type: ignore[misc]
                     a() if (c1() or c2()) else b())
        else:
            raise KeyError(f"{token!r} is neither a terminal given nor a function of Table 2")
    return stack[0]


@dataclass(frozen=True)
class Evaluation:
    """The outcome of running one program once."""

    fitness: float
    """Equation 1 of seed 000."""
    distance: float
    """Final end effector to target distance, px."""
    moves: int
    """Motor commands issued (steps of the budget used)."""
    solved: bool
    """Distance at most SUCCESS_PX."""
    final: Config
    """Final configuration."""


def evaluate(program: Program, source: MotionSource, start: Config, budget: int,
             trace: list[Config] | None = None) -> Evaluation:
    """Run ``program`` from ``start`` for at most ``budget`` motor commands."""
    if _is_plain_geometry(source):
        return source._evaluate(program, start, budget, trace)  # type: ignore[attr-defined]
    body = ArmBody(source, start, budget)
    body.run(compile_program(program, body.terminals()))
    if trace is not None:
        trace.extend(body.trace)
    return _outcome(body.distance, body.steps, body.config)


def _outcome(distance: float, steps: int, config: Sequence[int]) -> Evaluation:
    return Evaluation(fitness=fitness_of(distance), distance=distance, moves=steps,
                      solved=distance <= SUCCESS_PX, final=(config[0], config[1], config[2]))


def _is_plain_geometry(source: MotionSource) -> bool:
    """A GeometrySource whose begin and move are the model's (not overridden)."""
    kind = type(source)
    return (issubclass(kind, GeometrySource) and kind.begin is GeometrySource.begin
            and kind.move is GeometrySource.move)


_Runner = Callable[[Program, Config, int, "list[Config] | None"], Evaluation]
_Entry = ArmObservation | bool | None
_Moves = Callable[[int, int], tuple[Sequence[_Entry], Callable[[int], "ArmObservation | bool"]]]
"""The move table of a motor command (joint, delta) and what fills in one of its entries."""


def _own_moves(geometry: ArmGeometry) -> _Moves:
    """The geometry's shared move tables: only while observations are the geometry's own."""
    return lambda joint, delta: (geometry.move_table(joint, delta),
                                 partial(geometry.learn_move, joint, delta))


def _observed_moves(observe: Callable[[Config], ArmObservation]) -> _Moves:
    """Move tables that keep nothing: every step goes through ``observe``."""

    def moves(joint: int, delta: int) -> tuple[Sequence[_Entry],
                                               Callable[[int], ArmObservation | bool]]:
        limit = POSITIONS_PER_JOINT - 1 if delta > 0 else 0

        def learn(index: int) -> ArmObservation | bool:
            config = list(index_config(index))
            if config[joint] == limit:
                return False
            config[joint] += delta
            seen = observe(config)  # type: ignore[arg-type]
            return True if seen.hit else seen

        return _NothingKnown(), learn

    return moves


class _NothingKnown(Sequence[_Entry]):
    """A move table with every entry unknown."""

    def __getitem__(self, index: int) -> None:  # type: ignore[override]
        return None

    def __len__(self) -> int:
        return POSITIONS_PER_JOINT ** 3


def _geometry_runner(observe: Callable[[Config], ArmObservation], moves: _Moves) -> _Runner:
    """:func:`evaluate` on the ideal simulator: the same outcome, computed faster.

    The state of the arm lives in this frame's closure variables, which the terminals read and
    write without attribute look-ups: ``key`` is the configuration's
    :func:`robot_agents.config_index`, and a motor command is one read of its joint's move
    table (:meth:`robot_agents.ArmGeometry.move_table`) at ``key``, so a step made before (by
    any evaluation on the geometry) costs no call, no range test and no index arithmetic. The
    terminals are made once and every evaluation resets the state. Unless a trace is wanted,
    a pass that starts in the state of a recent pass (nearly every cycle a program falls into
    is only a pass or two long) ends the simulation of whole cycles: they are counted, not run.
    """
    obs: ArmObservation
    key = 0
    distance = 0.0
    steps = budget = 0
    closer = farther = hit_plus = hit_minus = False
    record: Callable[[Config], None] | None = None

    def motor_for(joint: int, delta: int) -> Node:
        table, learn = moves(joint, delta)
        clockwise = delta > 0
        stride = delta * POSITIONS_PER_JOINT ** (2 - joint)

        def motor() -> bool:
            nonlocal obs, key, distance, steps, closer, farther, hit_plus, hit_minus
            if steps >= budget or distance <= SUCCESS_PX:
                raise _Finished
            steps += 1
            seen = table[key]
            if seen is None:
                seen = learn(key)
            if seen is True or seen is False:  # a hit, or the end of the joint's range
                if clockwise:
                    hit_plus = seen
                else:
                    hit_minus = seen
                closer = farther = False
                return False
            key += stride
            if clockwise:
                hit_plus = False
            else:
                hit_minus = False
            now = seen.distance
            closer, farther = now < distance, now > distance
            distance, obs = now, seen
            if record is not None:
                record(seen.config)
            return True

        return motor

    terminals: dict[str, Node] = {
        "Sp": motor_for(0, 1), "Sm": motor_for(0, -1), "Ep": motor_for(1, 1),
        "Em": motor_for(1, -1), "Wp": motor_for(2, 1), "Wm": motor_for(2, -1),
        "Closer": lambda: closer, "Farther": lambda: farther,
        "HitPT": lambda: hit_plus, "HitNT": lambda: hit_minus,
        "OnTarget": lambda: distance < ON_TARGET_PX, "See": lambda: obs.see,
    }

    def run(program: Program, start: Config, budget_: int,
            trace: list[Config] | None) -> Evaluation:
        nonlocal obs, key, distance, steps, budget, closer, farther, hit_plus, hit_minus
        nonlocal record
        root = compile_program(program, terminals)
        obs = observe(start)
        key = config_index(start)
        distance, steps, budget = obs.distance, 0, budget_
        closer = farther = hit_plus = hit_minus = False
        record = trace.append if trace is not None else None
        # The pass-start states (the configuration's index and the four flags: all that a
        # later pass depends on) of the last three checks and the steps taken before each, the
        # most recent first. Every second pass is checked: half the cost, and a cycle is still
        # found at most two passes late (periods of 1, 2, 3, 4 and 6 passes; longer ones are
        # rare, and a check that finds them costs more than it saves).
        s1 = s2 = s3 = None
        t1 = t2 = t3 = 0
        watch = trace is None
        try:
            while distance > SUCCESS_PX:  # two passes per round, the first one checked
                if watch:
                    state = (key, closer, farther, hit_plus, hit_minus)
                    period = (steps - t1 if state == s1 else steps - t2 if state == s2
                              else steps - t3 if state == s3 else 0)
                    if period:  # > 0: each pass of a cycle makes a motor command
                        steps += (budget - steps) // period * period
                        watch = False
                    else:
                        s3, t3, s2, t2, s1, t1 = s2, t2, s1, t1, state, steps
                before = steps
                root()
                if steps == before or distance <= SUCCESS_PX:
                    break
                before = steps
                root()
                if steps == before:
                    break
        except _Finished:
            pass
        return _outcome(distance, steps, index_config(key))

    return run
