"""The reaching task of seed 000 written with DEAP's tree GP: the usual alternative to evofleet.

The interpreter follows DEAP's artificial-ant example: the function primitives return closures,
the terminals are bound methods of one module-level arm, ``gp.compile`` turns a tree into the
root closure, and the arm calls it again and again from the root. The semantics are those of
``workers._reaching``: Table 2's lazy functions, each motor command one step whether it moves or
not, a stop at ``SUCCESS_PX``, and an end when a pass issues no motor command. Observations come
from the same cached :meth:`robot_agents.ArmGeometry.observe`.

The GP loop is DEAP's generational one (``algorithms.varAnd``): tournament of 7, one-point
crossover 0.8, uniform mutation 0.1 with grow subtrees, grow initialisation to depth 4
(the root counted as depth 1), a population of 200, and a stop at fitness 1000, after 10
generations without a strict improvement of the best, or at an evaluation budget. Evaluations
run through a ``multiprocessing.Pool`` (spawn context) ``map``, each child with its own arm.

    python benchmarks/peer_deap.py --env A --seed 1 --workers 2 --json
    python benchmarks/peer_deap.py --env A --program "(IF-AND Closer See Sp (IF-NOT HitPT Ep Em))"
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import operator
import random
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from deap import base, creator, gp, tools
from deap.algorithms import varAnd

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import add_common_options, emit, load_env

from robot_agents import POSITIONS_PER_JOINT, ArmGeometry, parse_world
from schemas import REACHING, Program

__all__ = [
    "ReachingArm",
    "evaluate_text",
    "from_deap",
    "init_process",
    "install",
    "make_pset",
    "run_gp",
    "to_deap",
]

SUCCESS_PX = 2.0
"""Equation 1 of seed 000: fitness 1000 at or below this distance, px."""
ON_TARGET_PX = 3.0
"""OnTarget is true below this distance, px (Table 1)."""
MAX_FITNESS = 1000.0
INIT_HEIGHT = 3
"""Grow depth limit of the initial trees in DEAP's terms (edges): depth 4 with the root as 1."""
MUTATION_HEIGHT = 3
MAX_HEIGHT = 11
"""Deepest child kept (edges): depth 12 with the root as 1, as in the project's GPConfig."""
MAX_NODES = 200

_DEAP_NAME = {name: name.replace("-", "_") for name in REACHING.functions}
_OUR_NAME = {deap: ours for ours, deap in _DEAP_NAME.items()}

creator.create("FitnessMax", base.Fitness, weights=(1.0,))
creator.create("Individual", gp.PrimitiveTree, fitness=creator.FitnessMax)


class _Finished(Exception):
    """The budget is used up or the target reached in the middle of a pass."""


class ReachingArm:
    """The arm as DEAP's terminals see it (the ``AntSimulator`` of DEAP's ant example)."""

    def __init__(self, geometry: ArmGeometry, budget: int) -> None:
        self.observe = geometry.observe
        self.start = geometry.world.start
        self.budget = budget
        self.reset()

    def reset(self) -> None:
        self.config = list(self.start)
        self.obs = self.observe(self.start)
        self.distance = self.obs.distance
        self.steps = 0
        self.closer_flag = self.farther_flag = False
        self.hit_plus = self.hit_minus = False

    def _motor(self, joint: int, delta: int) -> bool:
        if self.steps >= self.budget or self.distance <= SUCCESS_PX:
            raise _Finished
        self.steps += 1
        target = self.config.copy()
        target[joint] += delta
        obs = None
        if 0 <= target[joint] < POSITIONS_PER_JOINT:
            obs = self.observe(target)
        hit = obs is not None and obs.hit
        if delta > 0:
            self.hit_plus = hit
        else:
            self.hit_minus = hit
        if obs is None or hit:
            self.closer_flag = self.farther_flag = False
            return False
        self.config = target
        self.closer_flag = obs.distance < self.distance
        self.farther_flag = obs.distance > self.distance
        self.distance = obs.distance
        self.obs = obs
        return True

    def sp(self) -> bool:
        return self._motor(0, 1)

    def sm(self) -> bool:
        return self._motor(0, -1)

    def ep(self) -> bool:
        return self._motor(1, 1)

    def em(self) -> bool:
        return self._motor(1, -1)

    def wp(self) -> bool:
        return self._motor(2, 1)

    def wm(self) -> bool:
        return self._motor(2, -1)

    def closer(self) -> bool:
        return self.closer_flag

    def farther(self) -> bool:
        return self.farther_flag

    def hit_pt(self) -> bool:
        return self.hit_plus

    def hit_nt(self) -> bool:
        return self.hit_minus

    def on_target(self) -> bool:
        return self.distance < ON_TARGET_PX

    def see(self) -> bool:
        return self.obs.see

    def run(self, routine: Callable[[], bool]) -> None:
        """Execute the program from its root until the budget ends or the target is reached."""
        self.reset()
        try:
            while self.distance > SUCCESS_PX:
                before = self.steps
                routine()
                if self.steps == before:
                    break
        except _Finished:
            pass

    def fitness(self) -> float:
        return MAX_FITNESS if self.distance <= SUCCESS_PX else MAX_FITNESS - self.distance


Node = Callable[[], bool]


def if_(c: Node, a: Node, b: Node) -> Node:
    return lambda: a() if c() else b()


def if_and(c1: Node, c2: Node, a: Node, b: Node) -> Node:
    return lambda: a() if (c1() and c2()) else b()


def if_or(c1: Node, c2: Node, a: Node, b: Node) -> Node:
    return lambda: a() if (c1() or c2()) else b()


def if_not(c: Node, a: Node, b: Node) -> Node:
    return lambda: b() if c() else a()


def make_pset(arm: ReachingArm) -> gp.PrimitiveSet:
    """Table 1 and 2 of seed 000 as a DEAP primitive set bound to ``arm``."""
    pset = gp.PrimitiveSet("REACHING", 0)
    for name, function in (("IF", if_), ("IF-AND", if_and), ("IF-OR", if_or),
                           ("IF-NOT", if_not)):
        pset.addPrimitive(function, REACHING.arity(name), name=_DEAP_NAME[name])
    terminals = {"Sp": arm.sp, "Sm": arm.sm, "Ep": arm.ep, "Em": arm.em, "Wp": arm.wp,
                 "Wm": arm.wm, "Closer": arm.closer, "Farther": arm.farther,
                 "HitPT": arm.hit_pt, "HitNT": arm.hit_nt, "OnTarget": arm.on_target,
                 "See": arm.see}
    for name in REACHING.terminals:
        pset.addTerminal(terminals[name], name=name)
    return pset


def to_deap(text: str) -> str:
    """``(IF-AND Closer See Sp (IF-NOT HitPT Ep Em))`` -> ``IF_AND(Closer, See, Sp, ...)``."""
    tokens = Program.from_text(text).tokens
    out: list[str] = []
    open_args: list[int] = []
    for token in tokens:
        arity = REACHING.arity(token)
        out.append(f"{_DEAP_NAME[token]}(" if arity else token)
        if arity:
            open_args.append(arity)
            continue
        while open_args:
            open_args[-1] -= 1
            if open_args[-1]:
                out.append(", ")
                break
            open_args.pop()
            out.append(")")
    return "".join(out)


def from_deap(tree: Iterable[Any]) -> str:
    """A DEAP tree back in the seeds' text form."""
    tokens = [_OUR_NAME.get(node.name, node.name) for node in tree]
    return Program.from_tokens(tokens).to_text()


# ------------------------------------------------------------------ per-process state
_ARM: ReachingArm | None = None
_PSET: gp.PrimitiveSet | None = None


def init_process(world_text: str, budget: int | None = None) -> None:
    """Build this process's arm and primitive set (a Pool initializer)."""
    world = parse_world(world_text)
    install(ArmGeometry(world), budget or world.steps)


def install(geometry: ArmGeometry, budget: int) -> None:
    """Evaluate on ``geometry`` (and its cache) from now on, ``budget`` moves each."""
    global _ARM, _PSET
    _ARM = ReachingArm(geometry, budget)
    _PSET = make_pset(_ARM)


def pset() -> gp.PrimitiveSet:
    if _PSET is None:
        raise RuntimeError("call init_process(world_text) first")
    return _PSET


def evaluate_tree(tree: Any) -> tuple[float, int]:
    """DEAP's evaluation function: compile, run on the arm, return (fitness, moves)."""
    assert _ARM is not None
    routine = gp.compile(tree, pset())
    _ARM.run(routine)
    return _ARM.fitness(), _ARM.steps


def evaluate_text(deap_text: str) -> tuple[float, int]:
    """Evaluation of a tree given as its DEAP string (what the pool's ``map`` ships)."""
    return evaluate_tree(deap_text)


# ------------------------------------------------------------------ the GP loop
def make_toolbox(seed: int) -> base.Toolbox:
    random.seed(seed)  # DEAP draws from the random module
    primitives = pset()
    toolbox = base.Toolbox()
    toolbox.register("expr", gp.genGrow, pset=primitives, min_=1, max_=INIT_HEIGHT)
    toolbox.register("individual", tools.initIterate, creator.Individual, toolbox.expr)
    toolbox.register("population", tools.initRepeat, list, toolbox.individual)
    toolbox.register("select", tools.selTournament, tournsize=7)
    toolbox.register("mate", gp.cxOnePoint)
    toolbox.register("expr_mut", gp.genGrow, min_=0, max_=MUTATION_HEIGHT)
    toolbox.register("mutate", gp.mutUniform, expr=toolbox.expr_mut, pset=primitives)
    for name in ("mate", "mutate"):
        toolbox.decorate(name, gp.staticLimit(key=operator.attrgetter("height"),
                                              max_value=MAX_HEIGHT))
        toolbox.decorate(name, gp.staticLimit(key=len, max_value=MAX_NODES))
    toolbox.register("evaluate", evaluate_text)
    return toolbox


def run_gp(world_text: str, seed: int, *, population: int = 200, workers: int = 2,
           max_evaluations: int | None = None, stagnation: int = 10,
           target: float = MAX_FITNESS) -> dict[str, Any]:
    """One generational DEAP run to a solution, stagnation or the budget."""
    started = time.perf_counter()
    init_process(world_text)
    toolbox = make_toolbox(seed)
    pool = None
    if workers > 0:
        pool = mp.get_context("spawn").Pool(workers, initializer=init_process,
                                            initargs=(world_text,))
        toolbox.register("map", pool.map)
    try:
        record = _evolve(toolbox, population, max_evaluations, stagnation, target)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    record.update(seed=seed, population=population, workers=workers,
                  wall_s=round(time.perf_counter() - started, 3))
    return record


def _evolve(toolbox: base.Toolbox, population: int, max_evaluations: int | None,
            stagnation: int, target: float) -> dict[str, Any]:
    hall = tools.HallOfFame(1)
    pop = toolbox.population(n=population)
    evaluations = _evaluate(toolbox, pop)
    hall.update(pop)
    generation, improved_at = 0, 0
    best = hall[0].fitness.values[0]
    reason = None
    while reason is None:
        if best >= target:
            reason = "solved"
        elif generation - improved_at >= stagnation:
            reason = "stagnation"
        elif max_evaluations is not None and evaluations >= max_evaluations:
            reason = "budget"
        else:
            offspring = varAnd(toolbox.select(pop, len(pop)), toolbox, cxpb=0.8, mutpb=0.1)
            evaluations += _evaluate(toolbox, offspring)
            pop[:] = offspring
            hall.update(pop)
            generation += 1
            if hall[0].fitness.values[0] > best:
                best, improved_at = hall[0].fitness.values[0], generation
    return {"peer": "deap", "solved": reason == "solved", "stop_reason": reason,
            "evaluations": evaluations, "generations": generation, "best_fitness": best,
            "best_program": from_deap(hall[0])}


def _evaluate(toolbox: base.Toolbox, individuals: list[Any]) -> int:
    invalid = [ind for ind in individuals if not ind.fitness.valid]
    outcomes = toolbox.map(toolbox.evaluate, [str(ind) for ind in invalid])
    for ind, (fitness, _moves) in zip(invalid, outcomes, strict=True):
        ind.fitness.values = (fitness,)
    return len(invalid)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_options(parser)
    parser.add_argument("--seed", type=int, default=1, help="run seed (default 1)")
    parser.add_argument("--runs", type=int, default=1, help="runs from seed, seed+1, ...")
    parser.add_argument("--population", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2,
                        help="Pool processes (0: evaluate in this process)")
    parser.add_argument("--max-evaluations", type=int, default=20_000,
                        help="evaluation budget (default 20000)")
    parser.add_argument("--program", help="evaluate this one program (seed text) and exit")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    env = load_env(args.env)
    if args.program:
        init_process(env.text)
        fitness, moves = evaluate_text(to_deap(args.program))
        emit({"peer": "deap", "env": env.world.name, "program": args.program,
              "fitness": fitness, "moves": moves}, args.json)
        return 0
    for seed in range(args.seed, args.seed + args.runs):
        record = run_gp(env.text, seed, population=args.population, workers=args.workers,
                        max_evaluations=args.max_evaluations)
        emit({"env": env.world.name, **record}, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
