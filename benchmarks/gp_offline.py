"""Off-line tree GP on one reaching world: SteadyState + the interpreter in one process.

For tuning the GP without zenoh, robots or a memo: every program is evaluated at once on the
ideal simulator, so the strategy sees results in ask order. Prints one JSON line per run
(seed, solved, evaluations, generations, best_fitness, wall_s, ...) and a closing summary line.

    python benchmarks/gp_offline.py --env A --seeds 10
    python benchmarks/gp_offline.py --world my.world --seeds 5 --set replacement=worst
    python benchmarks/gp_offline.py --free-goal 33,27,33   # obstacle-free, target at that pose
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from typing import Any

from coordinator import GPConfig, SteadyState
from robot_agents import ArmGeometry, World, WorldFileError, load_world, parse_world
from workers import GeometrySource, evaluate


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        world = free_world(args.free_goal) if args.free_goal else load_world(args.env or args.world)
    except WorldFileError as exc:
        raise SystemExit(str(exc)) from exc
    overrides = dict(_override(item) for item in args.set)
    overrides.setdefault("max_evaluations", args.max_evaluations)
    config = GPConfig(**overrides)
    runs = [run(world, config, seed) for seed in range(args.first_seed,
                                                        args.first_seed + args.seeds)]
    for record in runs:
        print(json.dumps({"world": world.name, **overrides, **record}), flush=True)
    print(json.dumps({"summary": True, "world": world.name, **overrides, **_summary(runs)}))
    return 0


FREE_WORLD = """format 1
image 320 240
base 160 228
target {x:.3f} {y:.3f} 5
start 30 30 30
steps 200
"""


def free_world(goal: str) -> World:
    """The obstacle-free world with the target at the end effector of configuration ``goal``."""
    try:
        config = [int(v) for v in goal.split(",")]
        if len(config) != 3:
            raise ValueError(goal)
    except ValueError:
        raise SystemExit(f"--free-goal {goal!r}: give three servo positions, "
                         "e.g. 33,27,33") from None
    probe = parse_world(FREE_WORLD.format(x=0.0, y=0.0))
    x, y = ArmGeometry(probe).points(config)[-1]
    return parse_world(FREE_WORLD.format(x=x, y=y), name=f"free-{goal.replace(',', '-')}")


def run(world: World, config: GPConfig, seed: int) -> dict[str, Any]:
    """One run from ``seed`` until the strategy says stop."""
    source = GeometrySource(ArmGeometry(world))
    strategy = SteadyState(config, seed)
    started = time.perf_counter()
    while strategy.stop_reason() is None:
        program = strategy.ask()
        if program is None:  # cannot happen in-process: every ask is told before the next
            raise RuntimeError("strategy had nothing to hand out")
        result = evaluate(program, source, world.start, world.steps)
        strategy.tell(program, result.fitness)
    best = strategy.best
    assert best is not None
    return {"seed": seed, "solved": strategy.stop_reason() == "solved",
            "stop_reason": strategy.stop_reason(), "evaluations": strategy.evaluations,
            "generations": round(strategy.generations, 3), "best_fitness": best[1],
            "best_program": best[0].to_text(),
            "wall_s": round(time.perf_counter() - started, 3)}


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    solved = [r for r in runs if r["solved"]]
    return {"runs": len(runs), "solved": len(solved),
            "median_evaluations_solved": (statistics.median(r["evaluations"] for r in solved)
                                          if solved else None),
            "mean_best_fitness": round(statistics.fmean(r["best_fitness"] for r in runs), 3),
            "wall_s": round(sum(r["wall_s"] for r in runs), 3)}


def _override(item: str) -> tuple[str, Any]:
    """``field=value`` for a GPConfig field, the value converted to the field's type."""
    name, sep, text = item.partition("=")
    types = {f.name: f.type for f in dataclasses.fields(GPConfig)}
    if not sep or name not in types:
        raise SystemExit(f"--set {item!r}: give field=value with a field of GPConfig "
                         f"({', '.join(types)})")
    kind = str(types[name])
    if text.lower() == "none":
        return name, None
    if "bool" in kind:
        if text.lower() not in ("true", "false"):
            raise SystemExit(f"--set {item!r}: give {name}=true or {name}=false")
        return name, text.lower() == "true"
    if "float" in kind:
        return name, float(text)
    if "int" in kind:
        return name, int(text)
    return name, text


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--env", help="shipped environment name, e.g. A")
    where.add_argument("--world", help="path to a .world file")
    where.add_argument("--free-goal", metavar="S,E,W",
                       help="obstacle-free world, target at this configuration's end effector")
    parser.add_argument("--seeds", type=int, default=10, help="number of runs (default 10)")
    parser.add_argument("--first-seed", type=int, default=0, help="seed of the first run")
    parser.add_argument("--max-evaluations", type=int, default=20_000,
                        help="evaluation budget per run (default 20000)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a GPConfig field (repeatable)")
    return parser


if __name__ == "__main__":
    sys.exit(main())
