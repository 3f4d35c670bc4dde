"""On-line GP through the shared memo, in one process, with a real store over zenoh.

The steady-state GP (seed 000, Table 3) evolves a reaching program; every evaluation runs
through :class:`workers.MemoSource` around the ideal arm standing in for the physical one
(1 s of robot time a physical or sync move), with the memo store served over a zenoh router on
loopback. Prints one JSON line per run with what Table 4 of seed 000 reports (recall, memory
used, estimated and actual time, speed-up) and how close the robot's moves came to the lower
bound, one physical observation per distinct configuration the run needed.

    python benchmarks/memo_inproc.py --env A
    python benchmarks/memo_inproc.py --env C --seeds 3 --max-evaluations 4000
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from memo_store import MemoClient, MemoService, MemoStorage, query_stats
from robot_agents import ArmObservation, Config, SimArm, WorldFileError, load_world
from schemas import free_endpoint, open_session
from workers import MemoSource, RobotClock, evaluate, memo_space_for

TARGETS = {"speedup": 50.0, "moves_over_lower_bound": 1.25, "memory_used": 0.03}
"""What the project aims at: speed-up at least, robot moves over the lower bound and memory
used at most."""


class _Needed:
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


def run(env: str, seed: int, max_evaluations: int, move_s: float) -> dict[str, Any]:
    try:
        from coordinator import GPConfig, SteadyState
    except ImportError as exc:
        raise SystemExit(f"memo_inproc needs coordinator.SteadyState ({exc}); skipping") from None
    world = load_world(env)
    endpoint = free_endpoint()
    with tempfile.TemporaryDirectory() as tmp, open_session("router", listen=[endpoint]), \
            open_session("client", connect=[endpoint]) as store_session, \
            open_session("client", connect=[endpoint]) as worker_session:
        storage = MemoStorage(Path(tmp) / "memo.db")
        with MemoService(store_session, storage):
            robot = SimArm(world, robot_id="arm-0")
            client = MemoClient(worker_session, memo_space_for(robot),
                                journal=Path(tmp) / "worker.journal")
            source = MemoSource(robot, client, RobotClock(move_s=move_s))
            needed = _Needed(source)
            strategy = SteadyState(GPConfig(max_evaluations=max_evaluations), seed)
            started = time.perf_counter()
            while strategy.stop_reason() is None:
                program = strategy.ask()
                assert program is not None  # in-process every ask is told before the next
                strategy.tell(program, evaluate(program, needed, world.start,
                                                world.steps).fitness)
            source.flush()
            wall = time.perf_counter() - started
            stats = query_stats(worker_session)["spaces"][client.spec.name]
            client.close()
        storage.close()
    best = strategy.best
    lower_bound = len(needed.configs)
    robot_moves = stats["physical_moves"] + stats["sync_moves"]
    misses = [e.misses for e in source.history]
    record = {
        "env": world.name, "seed": seed, "evaluations": strategy.evaluations,
        "stop_reason": strategy.stop_reason(), "best_fitness": best[1] if best else None,
        **{k: stats[k] for k in ("lookups", "hits", "misses", "recall", "entries",
                                 "memory_used", "physical_moves", "virtual_moves",
                                 "sync_moves", "robot_time_s", "compute_s", "actual_time_s",
                                 "estimated_time_without_memo_s", "speedup")},
        "lower_bound": lower_bound, "moves_over_lower_bound": robot_moves / lower_bound,
        "mean_misses_per_evaluation": sum(misses) / len(misses), "wall_s": wall,
    }
    record["targets_met"] = {
        "speedup": record["speedup"] >= TARGETS["speedup"],
        "moves_over_lower_bound": (record["moves_over_lower_bound"]
                                   <= TARGETS["moves_over_lower_bound"]),
        "memory_used": record["memory_used"] <= TARGETS["memory_used"]}
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="A", help="A..E or a .world file (default A)")
    parser.add_argument("--seeds", type=int, default=1, help="runs, one per seed (default 1)")
    parser.add_argument("--first-seed", type=int, default=0, help="seed of the first run")
    parser.add_argument("--max-evaluations", type=int, default=6000,
                        help="evaluation budget of a run (default 6000)")
    parser.add_argument("--move-s", type=float, default=1.0,
                        help="robot time of a physical or sync move, s (default 1)")
    args = parser.parse_args(argv)
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        try:
            record = run(args.env, seed, args.max_evaluations, args.move_s)
        except WorldFileError as exc:
            raise SystemExit(str(exc)) from exc
        print(json.dumps(record), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
