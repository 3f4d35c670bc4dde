"""The tree-program interpreter of the reaching task (seed 000, Tables 1 and 2, equation 1).

A program is compiled once into nested closures, then run from its root again and again
until the step budget (motor commands) is used up or the end effector is within
``SUCCESS_PX`` of the target. Function nodes are lazy: a child runs only when Table 2 says so.
Every motor command is one step, successful or not, so a program cannot stall the budget; a pass
that issues no motor command at all ends the evaluation (it would repeat forever).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from robot_agents import POSITIONS_PER_JOINT, ArmGeometry, ArmObservation, Config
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
        self.observe = geometry.observe

    def begin(self, start: Config) -> ArmObservation:
        return self.observe(start)

    def move(self, current: Config, target: Config) -> ArmObservation:
        return self.observe(target)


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
        target = self.config.copy()
        target[joint] += delta
        moved = 0 <= target[joint] < POSITIONS_PER_JOINT
        obs = None
        if moved:
            obs = self.source.move(tuple(self.config), tuple(target))  # type: ignore[arg-type]
            moved = not obs.hit
        hit = obs is not None and obs.hit
        if delta > 0:
            self.hit_plus = hit
        else:
            self.hit_minus = hit
        if not moved or obs is None:
            self.last_closer = self.last_farther = False
            return False
        self.config = target
        self.trace.append(obs.config)
        self.last_closer = obs.distance < self.distance
        self.last_farther = obs.distance > self.distance
        self.distance = obs.distance
        self.obs = obs
        return True

    def terminals(self) -> dict[str, Node]:
        """Table 1 of seed 000 as zero-argument callables."""
        motor = self.motor
        return {
            "Sp": lambda: motor(0, 1), "Sm": lambda: motor(0, -1),
            "Ep": lambda: motor(1, 1), "Em": lambda: motor(1, -1),
            "Wp": lambda: motor(2, 1), "Wm": lambda: motor(2, -1),
            "Closer": lambda: self.last_closer,
            "Farther": lambda: self.last_farther,
            "HitPT": lambda: self.hit_plus,
            "HitNT": lambda: self.hit_minus,
            "OnTarget": lambda: self.distance < ON_TARGET_PX,
            "See": lambda: self.obs.see,
        }


def _if(c: Node, a: Node, b: Node) -> Node:
    return lambda: a() if c() else b()


def _if_and(c1: Node, c2: Node, a: Node, b: Node) -> Node:
    return lambda: a() if (c1() and c2()) else b()


def _if_or(c1: Node, c2: Node, a: Node, b: Node) -> Node:
    return lambda: a() if (c1() or c2()) else b()


def _if_not(c: Node, a: Node, b: Node) -> Node:
    return lambda: b() if c() else a()


_FUNCTIONS: dict[str, Callable[..., Node]] = {
    "IF": _if, "IF-AND": _if_and, "IF-OR": _if_or, "IF-NOT": _if_not,
}


def compile_program(program: Program, terminals: dict[str, Node]) -> Node:
    """Turn prefix tokens into one closure, built right to left with a stack."""
    stack: list[Node] = []
    for token in reversed(program.tokens):
        builder = _FUNCTIONS.get(token)
        if builder is None:
            stack.append(terminals[token])
            continue
        arity = program.pset.arity(token)
        children = [stack.pop() for _ in range(arity)]
        stack.append(builder(*children))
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
    body = ArmBody(source, start, budget)
    root = compile_program(program, body.terminals())
    try:
        while body.distance > SUCCESS_PX:
            before = body.steps
            root()
            if body.steps == before:
                break
    except _Finished:
        pass
    if trace is not None:
        trace.extend(body.trace)
    return Evaluation(fitness=fitness_of(body.distance), distance=body.distance,
                      moves=body.steps, solved=body.distance <= SUCCESS_PX,
                      final=(body.config[0], body.config[1], body.config[2]))
