"""What sharing the memo buys a fleet: 1, 2 and 4 arms, one shared space or one each.

Each run is one steady-state GP (seed 000, Table 3) whose evaluations go to N simulated arms
working in parallel, each through its own :class:`workers.MemoSource` and memo client on a real
memo store over zenoh (loopback). Either every arm uses the one space of their world (*shared*:
what one arm observed, every arm knows), or each arm its own space (*own*: as if each had a
private memo; the same override of the space name as ``evofleet worker --memo-space``, or
``evofleet up --memo-per-worker``).

Time is the arms' robot time (1 s a physical or sync move, virtual moves cost none), and the
arms move at the same time: the fleet's clock is a discrete-event one. An arm may act (look
up, breed, take or hand in a job, observe) only while its own robot clock is the earliest of
the fleet's, so it sees exactly what the others observed before that moment; a move ends (and
its observation exists) when the arm's clock has passed it. *Robot time to solution* is the
fleet's clock when the evaluation that reached the target fitness ended: the wall-clock time
of the fleet's robots, the maximum over arms of the robot time each spent up to then (compute
time is left out; Table 4 shows it is about 1 % of robot time). Also reported: every arm's
robot time at the end, physical and sync moves of all arms up to the solution, recall.

(``evofleet up --workers N --online`` runs the same arms as processes, but with robot time only
accounted, not waited for, its workers take jobs at the pace of their computers, not of their
robots; this benchmark paces them by robot time.)

    python benchmarks/fleet.py                    # env B, arms 1 2 4, shared and own, 3 seeds
    python benchmarks/fleet.py --env C --seeds 5 --arms 1 4 --memo-entry step
    python benchmarks/fleet.py --from runs.jsonl --write-docs              # no runs
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from memo_store import MemoClient, MemoService, MemoStorage
from robot_agents import SimArm, World, load_world
from schemas import free_endpoint, open_session
from workers import MemoSource, RobotClock, evaluate, memo_space_for

TARGET_RATIO = 1.0 / 3.0
"""Four arms sharing one space should need at most this much of one arm's robot time."""
HEADING = "## Fleet — one memo for many arms"


class _Stopped(Exception):
    """Raised in an arm's thread when the run ended while the arm was moving."""


class FleetClock:
    """The robot clocks of N arms moving in parallel; one arm acts at a time, the earliest."""

    def __init__(self, arms: int) -> None:
        self.times = [0.0] * arms
        self.active = [True] * arms
        self.holder = 0
        self.stopped = False
        self.moves: list[list[tuple[float, str]]] = [[] for _ in range(arms)]
        self._cond = threading.Condition()

    def _earliest(self) -> int:
        return min((t, i) for i, t in enumerate(self.times) if self.active[i])[1]

    def wait_turn(self, arm: int) -> None:
        with self._cond:
            while self.holder != arm and not self.stopped:
                self._cond.wait()
            if self.stopped:
                raise _Stopped

    def advance(self, arm: int, seconds: float, kind: str) -> None:
        """Arm ``arm`` (acting now) spends ``seconds`` of robot time; it acts again when its
        clock is once more the earliest."""
        with self._cond:
            self.times[arm] += seconds
            self.moves[arm].append((self.times[arm], kind))
            self.holder = self._earliest()
            self._cond.notify_all()
        self.wait_turn(arm)

    def stop(self) -> None:
        with self._cond:
            self.stopped = True
            self._cond.notify_all()

    def retire(self, arm: int) -> None:
        with self._cond:
            self.active[arm] = False
            if any(self.active):
                self.holder = self._earliest()
            self._cond.notify_all()


class ArmClock(RobotClock):
    """One arm's robot clock inside the fleet's."""

    def __init__(self, fleet: FleetClock, arm: int, move_s: float) -> None:
        super().__init__(move_s=move_s)
        self.fleet, self.arm = fleet, arm

    def physical_move(self) -> float:
        return self._spend(self.move_s, "physical")

    def sync_move(self) -> float:
        return self._spend(self.sync_move_s, "sync")

    def _spend(self, seconds: float, kind: str) -> float:
        self.charge(seconds)
        self.fleet.advance(self.arm, seconds, kind)
        return seconds


@dataclasses.dataclass
class _Run:
    strategy: Any
    world: World
    clock: FleetClock
    sources: list[MemoSource]
    solution_s: float | None = None
    error: BaseException | None = None


def _arm_loop(run: _Run, arm: int) -> None:
    source, clock = run.sources[arm], run.clock
    try:
        clock.wait_turn(arm)
        while run.strategy.stop_reason() is None:
            program = run.strategy.ask()
            if program is None:  # nothing to breed from yet: the arm idles a second
                clock.advance(arm, 1.0, "idle")
                continue
            fitness = evaluate(program, source, run.world.start, run.world.steps).fitness
            source.end_evaluation()
            run.strategy.tell(program, fitness)
        if run.solution_s is None:
            run.solution_s = clock.times[arm]
            clock.stop()
    except _Stopped:
        pass
    except BaseException as exc:  # handed to the main thread
        run.error = exc
        clock.stop()
    finally:
        clock.retire(arm)


def run(env: str, seed: int, arms: int, shared: bool, args: argparse.Namespace
        ) -> dict[str, Any]:
    from coordinator import GPConfig, SteadyState

    world = load_world(env)
    endpoint = free_endpoint()
    clock = FleetClock(arms)
    with tempfile.TemporaryDirectory() as tmp, open_session("router", listen=[endpoint]), \
            open_session("client", connect=[endpoint]) as store_session:
        storage = MemoStorage(Path(tmp) / "memo.db")
        sessions = [open_session("client", connect=[endpoint]) for _ in range(arms)]
        try:
            with MemoService(store_session, storage):
                sources = [_source(world, i, shared, sessions[i], clock, args)
                           for i in range(arms)]
                config = GPConfig(max_evaluations=args.max_evaluations)
                state = _Run(SteadyState(config, seed), world, clock, sources)
                started = time.perf_counter()
                threads = [threading.Thread(target=_arm_loop, args=(state, i), daemon=True)
                           for i in range(arms)]
                for thread in threads:
                    thread.start()
                for thread in threads:
                    thread.join()
                wall = time.perf_counter() - started
                if state.error is not None:
                    raise state.error
                for source in sources:
                    source.abort_evaluation()  # the evaluations cut short by the solution
                    source.client.close()
        finally:
            for session in sessions:
                session.close()
        storage.close()
    return _record(env, seed, arms, shared, state, wall, args)


def _source(world: World, arm: int, shared: bool, session: Any, clock: FleetClock,
            args: argparse.Namespace) -> MemoSource:
    robot = SimArm(world, robot_id=f"arm-{arm}")
    spec = memo_space_for(robot)
    if not shared:  # as MemoBackend(space=...) does for a space name given by the operator
        name = f"own-arm-{arm}"
        spec = dataclasses.replace(spec, name=name, calibration=name)
    client = MemoClient(session, spec)
    return MemoSource(robot, client, ArmClock(clock, arm, args.move_s), entry=args.memo_entry)


def _record(env: str, seed: int, arms: int, shared: bool, state: _Run, wall: float,
            args: argparse.Namespace) -> dict[str, Any]:
    strategy, clock = state.strategy, state.clock
    until = state.solution_s if state.solution_s is not None else max(clock.times)
    done = [[kind for end, kind in moves if end <= until] for moves in clock.moves]
    totals = [s.totals for s in state.sources]
    lookups, hits = sum(t.lookups for t in totals), sum(t.hits for t in totals)
    best = strategy.best
    return {
        "env": env, "seed": seed, "arms": arms, "memo": "shared" if shared else "own",
        "memo_entry": args.memo_entry, "solved": strategy.stop_reason() == "solved",
        "stop_reason": strategy.stop_reason(), "evaluations": strategy.evaluations,
        "best_fitness": best[1] if best else None,
        "robot_time_to_solution_s": until,
        "arm_robot_time_s": [round(t, 1) for t in clock.times],
        "physical_moves": sum(d.count("physical") for d in done),
        "sync_moves": sum(d.count("sync") for d in done),
        "lookups": lookups, "hits": hits, "recall": hits / lookups if lookups else None,
        "wall_s": round(wall, 1),
    }


def _mean(records: list[dict[str, Any]], key: str) -> float:
    return statistics.fmean(float(r[key]) for r in records)


def summarise(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    groups: dict[tuple[int, str], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["arms"], r["memo"]), []).append(r)
    one = [r for (arms, _), rs in groups.items() if arms == 1 for r in rs]
    base = _mean(one, "robot_time_to_solution_s") if one else None
    rows = []
    for (arms, memo), rs in sorted(groups.items()):
        time_s = _mean(rs, "robot_time_to_solution_s")
        rows.append({"kind": "summary", "arms": arms, "memo": memo, "runs": len(rs),
                     "solved": sum(r["solved"] for r in rs),
                     "robot_time_to_solution_s": time_s,
                     "of_one_arm": time_s / base if base else None,
                     "physical_moves": _mean(rs, "physical_moves"),
                     "sync_moves": _mean(rs, "sync_moves"),
                     "evaluations": _mean(rs, "evaluations"), "recall": _mean(rs, "recall"),
                     "moves_per_evaluation": statistics.fmean(
                         (r["physical_moves"] + r["sync_moves"]) / r["evaluations"]
                         for r in rs)})
    return rows


def run_all(args: argparse.Namespace) -> list[dict[str, Any]]:
    records = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        for arms in args.arms:
            for shared in ((True,) if arms == 1 else (True, False)):
                record = run(args.env, seed, arms, shared, args)
                records.append(record)
                print(json.dumps({"kind": "run", **record}), flush=True)
    return records


def markdown(rows: list[dict[str, Any]], records: list[dict[str, Any]]) -> str:
    seeds = sorted({r["seed"] for r in records})
    arms = sorted({r["arms"] for r in records})
    first = records[0]
    command = (f"python benchmarks/fleet.py --env {first['env']} --arms "
               f"{' '.join(map(str, arms))} --seeds {len(seeds)} --first-seed {seeds[0]} "
               f"--memo-entry {first['memo_entry']}")
    lines = [
        HEADING, "",
        f"Measured with `{command}`: one steady-state GP (Table 3) whose evaluations go to N "
        f"simulated arms in parallel, environment {first['env']}, each arm with its own memo "
        "client on one real memo store over zenoh; the arms share one space (*shared*) or "
        "each has its own (*own*, as with `evofleet up --memo-per-worker`). The arms move at "
        "the same time, so the fleet runs on a discrete-event robot clock: an arm acts only "
        "while its robot clock is the fleet's earliest, and sees what the others observed "
        "before then. *Robot time to solution* is the fleet's clock when the solving "
        "evaluation ended (for a run that stopped unsolved, when it stopped), the maximum "
        "over the arms of the robot time each had spent "
        "(compute time left out); *of one arm* divides it by one arm's. Moves are every "
        "arm's up to the solution; means over the seeds. How many evaluations a run needs "
        "varies a lot from seed to seed (the GP, not the memo); *robot moves / evaluation* "
        "is free of that.", "",
        "| arms | memo | solved | robot time to solution, h | of one arm | physical moves | "
        "sync moves | evaluations | robot moves / evaluation | recall % |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        ratio = "-" if row["of_one_arm"] is None else f"{row['of_one_arm']:.2f}"
        lines.append(f"| {row['arms']} | {row['memo']} | {row['solved']}/{row['runs']} | "
                     f"{row['robot_time_to_solution_s'] / 3600:.2f} | {ratio} | "
                     f"{row['physical_moves']:.0f} | {row['sync_moves']:.0f} | "
                     f"{row['evaluations']:.0f} | {row['moves_per_evaluation']:.1f} | "
                     f"{100 * row['recall']:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="B", help="A..E or a .world file (default B)")
    parser.add_argument("--arms", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--seeds", type=int, default=3, help="runs per setting (default 3)")
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--memo-entry", choices=["step", "line"], default="line",
                        help="how a miss enters the unknown configuration (default line)")
    parser.add_argument("--max-evaluations", type=int, default=20_000,
                        help="evaluation budget of a run (default 20000)")
    parser.add_argument("--move-s", type=float, default=1.0,
                        help="robot time of a physical or sync move, s (default 1)")
    parser.add_argument("--write-docs", action="store_true",
                        help="write the table into docs/results.md (this section only)")
    parser.add_argument("--from", dest="saved", type=Path, nargs="+", metavar="JSONL",
                        help="no runs: tabulate the run lines previous invocations printed")
    args = parser.parse_args(argv)
    if args.saved:
        records = [r for path in args.saved for r in map(json.loads,
                                                        path.read_text().splitlines())
                   if r.get("kind") == "run"]
    else:
        records = run_all(args)
    rows = summarise(records)
    for row in rows:
        print(json.dumps(row), flush=True)
    four = [r for r in rows if r["arms"] == 4 and r["memo"] == "shared"]
    if four and four[0]["of_one_arm"] is not None:
        print(json.dumps({"kind": "target", "four_shared_of_one_arm": four[0]["of_one_arm"],
                          "target": TARGET_RATIO,
                          "met": four[0]["of_one_arm"] <= TARGET_RATIO}), flush=True)
    if args.write_docs:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from table4 import write_section

        write_section(markdown(rows, records), heading=HEADING)
    return 0


if __name__ == "__main__":
    sys.exit(main())
