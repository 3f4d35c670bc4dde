"""Evaluations per second of the reaching interpreter against the DEAP peer, on one core.

Both sides run the same program texts (grow, depth 4, fixed seed) in this process, on one
shared :class:`robot_agents.ArmGeometry` whose observation cache is warmed by one untimed pass,
so the timing is of interpretation alone. Before timing, every program's fitness and move count
must agree between the two sides. Times are CPU time of this process (``time.process_time``),
the least of alternating rounds, so other work on the machine changes them little.

* ``parsed``: programs already held as objects (``schemas.Program`` / DEAP ``PrimitiveTree``),
  as in a GP loop; each evaluation compiles the tree and runs it.
* ``text``: each evaluation also parses the seed's text form.

``--programs evolved`` times the programs a GP run evaluates once it is under way instead of
random ones: for each environment, three steady-state runs (seeds 1, 2, 3, the project's
GPConfig, 20,000 evaluations at most, evaluated in process as in ``gp_offline.py``) are made
first, and the programs each asks in the second half of its course, without repeats (a worker
answers a repeat from the outcomes it keeps, DEAP does not evaluate an unchanged copy), are the
set. The set follows from the seeds alone.

    python benchmarks/interpreter.py --json
    python benchmarks/interpreter.py --programs 5000 --repeats 5 --profile ours
    python benchmarks/interpreter.py --envs B C E --programs evolved --json
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import peer_deap
from _common import (
    add_common_options,
    emit,
    load_env,
    machine,
    program_texts,
    rounded,
    save_plot,
    time_calls,
)
from deap import gp

from coordinator import GPConfig, SteadyState
from robot_agents import ArmGeometry, World
from schemas import Program
from workers import GeometrySource, evaluate

Workload = Callable[[], int]
EVOLVED_SEEDS = (1, 2, 3)
"""Seeds of the steady-state runs whose programs make the ``evolved`` set."""
EVOLVED_MAX_EVALUATIONS = 20_000


def evolved_texts(world: World, seeds: tuple[int, ...] = EVOLVED_SEEDS) -> list[str]:
    """Programs asked in the second half of steady-state runs on ``world``, each run's once."""
    texts: list[str] = []
    for seed in seeds:
        source = GeometrySource(ArmGeometry(world))  # not the timed geometry: its cache is cold
        strategy = SteadyState(GPConfig(max_evaluations=EVOLVED_MAX_EVALUATIONS), seed)
        asked: list[str] = []
        while strategy.stop_reason() is None:
            program = strategy.ask()
            if program is None:
                raise RuntimeError("strategy had nothing to hand out")
            asked.append(program.to_text())
            strategy.tell(program, evaluate(program, source, world.start, world.steps).fitness)
        texts.extend(dict.fromkeys(asked[len(asked) // 2:]))
    return texts


def program_set(world: World, programs: str, seed: int) -> list[str]:
    """The texts of ``--programs``: a count of random programs, or ``evolved``."""
    return evolved_texts(world) if programs == "evolved" else program_texts(int(programs), 4, seed)


def ours_parsed(programs: list[Program], geometry: ArmGeometry) -> Workload:
    start, budget = geometry.world.start, geometry.world.steps

    def work() -> int:
        source = GeometrySource(geometry)
        return sum(evaluate(p, source, start, budget).moves for p in programs)

    return work


def ours_text(texts: list[str], geometry: ArmGeometry) -> Workload:
    start, budget = geometry.world.start, geometry.world.steps

    def work() -> int:
        source = GeometrySource(geometry)
        return sum(evaluate(Program.from_text(t), source, start, budget).moves for t in texts)

    return work


def deap_parsed(trees: list[Any]) -> Workload:
    def work() -> int:
        return sum(peer_deap.evaluate_tree(tree)[1] for tree in trees)

    return work


def deap_text(texts: list[str]) -> Workload:
    primitives = peer_deap.pset()

    def work() -> int:
        return sum(peer_deap.evaluate_tree(gp.PrimitiveTree.from_string(t, primitives))[1]
                   for t in texts)

    return work


def check_agreement(texts: list[str], geometry: ArmGeometry) -> int:
    """Total moves; raises if any program's outcome differs between the two sides."""
    source, world = GeometrySource(geometry), geometry.world
    total = 0
    for text in texts:
        ours = evaluate(Program.from_text(text), source, world.start, world.steps)
        theirs = peer_deap.evaluate_text(peer_deap.to_deap(text))
        if (ours.fitness, ours.moves) != theirs:
            raise SystemExit(f"the interpreters disagree on {text}: evofleet "
                             f"{(ours.fitness, ours.moves)}, DEAP {theirs}")
        total += ours.moves
    return total


def measure(world: World, programs: str, repeats: int, seed: int) -> list[dict[str, Any]]:
    texts = program_set(world, programs, seed)
    kind = "evolved" if programs == "evolved" else "random"
    count = len(texts)
    tokens = sum(len(Program.from_text(t).tokens) for t in texts) / count
    geometry = ArmGeometry(world)
    peer_deap.install(geometry, world.steps)
    moves = check_agreement(texts, geometry)  # also the warm-up pass of the shared cache
    parsed = [Program.from_text(t) for t in texts]
    deap_texts = [peer_deap.to_deap(t) for t in texts]
    trees = [gp.PrimitiveTree.from_string(t, peer_deap.pset()) for t in deap_texts]
    records = []
    for mode, ours, theirs in (("parsed", ours_parsed(parsed, geometry), deap_parsed(trees)),
                               ("text", ours_text(texts, geometry), deap_text(deap_texts))):
        ours_t, theirs_t = _alternate(ours, theirs, repeats)
        records.append(rounded({
            "benchmark": "interpreter", "mode": mode, "env": world.name,
            "program_set": kind, "programs": count,
            "tokens_per_program": tokens, "moves": moves, "repeats": repeats,
            "evofleet_evals_per_s": count / ours_t, "deap_evals_per_s": count / theirs_t,
            "evofleet_us_per_eval": 1e6 * ours_t / count,
            "deap_us_per_eval": 1e6 * theirs_t / count,
            "ratio": theirs_t / ours_t, "cache_entries": len(geometry._cache),
            **machine()}))
    return records


def _alternate(ours: Workload, theirs: Workload, repeats: int) -> tuple[float, float]:
    """Least CPU time of each side over ``repeats`` alternating rounds, s."""
    best_ours = best_theirs = float("inf")
    for _ in range(repeats):
        best_ours = min(best_ours, time_calls(ours, 1, time.process_time).best_s)
        best_theirs = min(best_theirs, time_calls(theirs, 1, time.process_time).best_s)
    return best_ours, best_theirs


def profile(world: World, programs: str, seed: int, side: str, top: int) -> None:
    texts = program_set(world, programs, seed)
    geometry = ArmGeometry(world)
    peer_deap.install(geometry, world.steps)
    check_agreement(texts, geometry)
    if side == "ours":
        work = ours_parsed([Program.from_text(t) for t in texts], geometry)
    else:
        work = deap_parsed([gp.PrimitiveTree.from_string(peer_deap.to_deap(t), peer_deap.pset())
                            for t in texts])
    profiler = cProfile.Profile()
    profiler.runcall(work)
    pstats.Stats(profiler, stream=sys.stderr).sort_stats("tottime").print_stats(top)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_options(parser)
    parser.add_argument("--programs", type=_program_count, default="1000",
                        help="random programs (default 1000), or 'evolved'")
    parser.add_argument("--repeats", type=int, default=5, help="timed rounds per side")
    parser.add_argument("--seed", type=int, default=2026, help="seed of the program set")
    parser.add_argument("--profile", choices=["ours", "deap"],
                        help="print a cProfile of one side to stderr instead")
    parser.add_argument("--top", type=int, default=25, help="profile lines shown")
    parser.add_argument("--envs", nargs="+", help="several environments (overrides --env)")
    parser.add_argument("--plot", action="store_true",
                        help="save docs/img/perf_interpreter.png")
    args = parser.parse_args(argv)
    if args.profile:
        profile(load_env(args.env).world, args.programs, args.seed, args.profile, args.top)
        return 0
    records = []
    for env in args.envs or [args.env]:
        for record in measure(load_env(env).world, args.programs, args.repeats, args.seed):
            emit(record, args.json)
            records.append(record)
    if args.plot:
        plot([r for r in records if r["mode"] == "parsed"])
    return 0


def _program_count(text: str) -> str:
    if text != "evolved" and not (text.isdigit() and int(text) > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: give a count of programs or 'evolved'")
    return text


def plot(records: list[dict[str, Any]]) -> None:
    def draw(axes: Any) -> None:
        envs = [r["env"] for r in records]
        xs = range(len(envs))
        axes.bar([x - 0.2 for x in xs], [r["evofleet_evals_per_s"] for r in records], 0.4,
                 label="evofleet (workers.evaluate)")
        axes.bar([x + 0.2 for x in xs], [r["deap_evals_per_s"] for r in records], 0.4,
                 label="DEAP peer (gp.compile + closures)")
        for x, r in zip(xs, records, strict=True):
            axes.annotate(f"{r['ratio']:.1f}x", (x - 0.2, r["evofleet_evals_per_s"]),
                          ha="center", va="bottom", fontsize=8)
        axes.set_xticks(list(xs), envs)
        axes.set_xlabel("environment")
        axes.set_ylabel("evaluations per second (one core)")
        axes.set_ylim(top=1.3 * max(r["evofleet_evals_per_s"] for r in records))
        axes.legend(fontsize=8, ncol=2, loc="upper left")

    title = ("Interpreter, evolved programs, warm memo" if records[0]["program_set"] == "evolved"
             else f"Interpreter, {records[0]['programs']} grow-4 programs, warm memo")
    save_plot("interpreter" if records[0]["program_set"] == "random" else "interpreter_evolved",
              draw, title)


if __name__ == "__main__":
    sys.exit(main())
