"""Memo size and store look-up rate as the arm's degrees of freedom grow (3 to 7 joints).

Per number of joints ``n``: a synthetic planar arm (:class:`robot_agents.SyntheticArm`: ``n``
equal links with the 3-DOF arm's total reach, 60 positions a joint, 3 degrees apart, in the
world's obstacles), the primitives of seed 000 with a ``p``/``m`` motor terminal per joint
(:func:`robot_agents.synthetic_primitives`), and ``--programs`` random programs (grow, depth 4,
root a function, one seed) evaluated from the world's start through a memo: a fresh
:class:`memo_store.MemoStorage` (SQLite, WAL) served by a :class:`memo_store.MemoService` on a
loopback router, and a :class:`memo_store.MemoClient` in the space of ``dof = n``. A look-up
the client's cache (or the running evaluation's own observations) answers is a hit; a miss is
observed on the arm, and the evaluation's observations are recorded together when it ends. The
client is the space's only one, so the store never knows a key its cache does not: a local miss
is a memo miss without a read-through query.

Then, per ``n``: distinct configurations (memo entries) and their fraction of ``60^n``, bytes
of the database files, bytes a fresh client holds after reading the whole space (its Python
allocations, ``tracemalloc``: as the entries arrived, and once each was looked up), recall
(hits / look-ups, from the store's statistics) and the store's look-up rate over zenoh:
``--lookup-keys`` visited keys (a random order, each visited key once before any is asked
again, so that every size asks as many) asked at once by a client without a cache, which sends
them in as few batches as the space allows; with an entry built for each key
(``MemoClient.lookup``) and taken into the cache only (``MemoClient.fetch``); best of
``--repeats``, per second of wall time and of the process's CPU time. Entries and scores are
checked: store, client and a re-read agree on the entries, and every program scores through
the memo as on the bare model.

The interpreter is generic over the joints (the workers' one names three): its motor commands
act on any joint and the rest (Table 2's functions, the sensing terminals, the step budget, the
end of a pass without a motor command) is the workers'; before measuring, it must agree with
``workers.evaluate`` on every program with three joints of the real arm's links.

    python benchmarks/scaling_dof.py --json
    python benchmarks/scaling_dof.py --dof 3 4 5 6 7 --programs 200 --plot --json
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import emit, load_env, machine, rounded, save_plot

from coordinator import initial_programs
from memo_store import (
    MAX_GRID,
    MAX_KEYS,
    Counters,
    Entry,
    MemoClient,
    MemoService,
    MemoStorage,
    Observation,
    SpaceSpec,
    query_stats,
)
from robot_agents import (
    SENSING_TERMINALS,
    ArmGeometry,
    ArmObservation,
    SyntheticArm,
    World,
    motor_terminals,
    synthetic_primitives,
)
from schemas import Program, free_endpoint, open_session
from workers import (
    SUCCESS_PX,
    ArmBody,
    Evaluation,
    GeometrySource,
    MotionSource,
    compile_program,
    evaluate,
    fitness_of,
)

ROBOT = "synthetic-arm"


# ------------------------------------------------------------------ the generic interpreter
class JointBody(ArmBody):
    """:class:`workers.ArmBody` (whose motor command takes any number of joints) with the
    terminals of an arm of ``dof`` joints."""

    def joint_terminals(self, dof: int) -> dict[str, Callable[[], bool]]:
        """Table 1 for ``dof`` joints: a motor command per joint and direction, and the
        sensing terminals as the workers' body defines them."""
        terminals: dict[str, Callable[[], bool]] = {
            name: partial(self.motor, joint, delta) for name, joint, delta in motor_terminals(dof)}
        sensing = self.terminals()
        terminals.update({name: sensing[name] for name in SENSING_TERMINALS})
        return terminals


def run_program(program: Program, source: MotionSource, start: Sequence[int], budget: int,
                dof: int) -> Evaluation:
    """``workers.evaluate`` for an arm of ``dof`` joints."""
    body = JointBody(source, tuple(start), budget)  # type: ignore[arg-type]
    body.run(compile_program(program, body.joint_terminals(dof)))
    return Evaluation(fitness=fitness_of(body.distance), distance=body.distance,
                      moves=body.steps, solved=body.distance <= SUCCESS_PX,
                      final=tuple(body.config))  # type: ignore[arg-type]


class ArmSource:
    """The synthetic arm's model as a motion source (no memo)."""

    def __init__(self, arm: SyntheticArm) -> None:
        self.arm = arm

    def begin(self, start: Sequence[int]) -> ArmObservation:
        return self.arm.observe(start)

    def move(self, current: Sequence[int], target: Sequence[int]) -> ArmObservation:
        return self.arm.observe(target)


def check_interpreter(world: World, programs: list[Program]) -> None:
    """Refuse to measure unless the generic interpreter agrees with the workers' one."""
    source = GeometrySource(ArmGeometry(world))
    arm = ArmSource(SyntheticArm(world, 3, links=world.links))
    for program in programs:
        ours = run_program(program, arm, world.start, world.steps, 3)
        theirs = evaluate(program, source, world.start, world.steps)
        if (ours.fitness, ours.moves, ours.final) != (theirs.fitness, theirs.moves,
                                                      theirs.final):
            raise SystemExit(f"the generic interpreter disagrees on {program.to_text()}: "
                             f"{ours} vs {theirs}; not measuring")


# ------------------------------------------------------------------ evaluation through the memo
class MemoMotion:
    """A motion source that asks the memo first and observes the arm only on a miss."""

    def __init__(self, arm: SyntheticArm, client: MemoClient) -> None:
        self.arm = arm
        self.client = client
        self.lookups = self.hits = 0
        self._staged: dict[tuple[int, ...], ArmObservation] = {}

    def begin(self, start: Sequence[int]) -> ArmObservation:
        self.end_evaluation()
        return self._request(tuple(start))

    def move(self, current: Sequence[int], target: Sequence[int]) -> ArmObservation:
        return self._request(tuple(target))

    def _request(self, key: tuple[int, ...]) -> ArmObservation:
        self.lookups += 1
        entry = self.client.peek(key)
        if entry is not None:
            self.hits += 1
            return _as_observation(entry)
        staged = self._staged.get(key)
        if staged is not None:  # observed earlier in this evaluation
            self.hits += 1
            return staged
        obs = self._staged[key] = self.arm.observe(key)
        return obs

    def end_evaluation(self) -> None:
        """Hand the evaluation's observations to the memo, in one acknowledged batch."""
        if self._staged:
            self.client.record_many([self._observation(o) for o in self._staged.values()])
            self._staged.clear()

    def _observation(self, obs: ArmObservation) -> Observation:
        return self.client.new_observation(obs.config, obs.points, obs.hit, obs.see,
                                           obs.distance, ROBOT, physical=False)

    def report(self) -> None:
        """Send the look-up counts to the store (its statistics give the recall)."""
        misses = self.lookups - self.hits
        self.client.count(Counters(lookups=self.lookups, hits=self.hits, misses=misses,
                                   physical_moves=misses, virtual_moves=self.hits))
        if not self.client.flush():
            raise SystemExit("the memo store did not acknowledge every observation")


def _as_observation(entry: Entry) -> ArmObservation:
    return ArmObservation(config=entry.key, points=entry.points,  # type: ignore[arg-type]
                          hit=entry.hit, see=entry.see, distance=entry.distance)


# ------------------------------------------------------------------ one number of joints
def space_for(arm: SyntheticArm) -> SpaceSpec:
    return SpaceSpec(name=f"arm{arm.dof}-synthetic.{arm.world.name}.ideal.sim",
                     model=f"arm{arm.dof}-synthetic", world=arm.world.name, dof=arm.dof,
                     marks=arm.dof + 1)


def workload(arm: SyntheticArm, programs: list[Program], client: MemoClient
             ) -> dict[str, Any]:
    """Evaluate every program through the memo; each must score as on the bare model."""
    memo, model = MemoMotion(arm, client), ArmSource(arm)
    budget, solved, best, seconds = arm.world.steps, 0, -math.inf, 0.0
    for program in programs:
        started = time.perf_counter()
        through_memo = run_program(program, memo, arm.start, budget, arm.dof)
        memo.end_evaluation()
        seconds += time.perf_counter() - started
        bare = run_program(program, model, arm.start, budget, arm.dof)
        if (through_memo.fitness, through_memo.moves) != (bare.fitness, bare.moves):
            raise SystemExit(f"{program.to_text()} scored {through_memo} through the memo "
                             f"but {bare} on the model; not measuring")
        solved += through_memo.solved
        best = max(best, through_memo.fitness)
    memo.report()
    return {"solved": solved, "best_fitness": best, "evaluations_s": seconds}


def lookup_rate(session: Any, spec: SpaceSpec, keys: list[tuple[int, ...]], repeats: int,
                entries: bool) -> tuple[float, float]:
    """Keys a second the store answers over zenoh, asked all at once by a client without a
    cache (it sends as few batches as the space allows), with ``entries`` built for every key
    (``MemoClient.lookup``) or only taken into the cache (``MemoClient.fetch``). Per second of
    wall time and per second of this process's CPU time (router, store and client all run
    here, so that second moves less with other work on the machine); best repeat of each."""
    wall = cpu = math.inf
    for _ in range(repeats):
        with MemoClient(session, spec, preload=False, prefetch=False) as client:
            started, used = time.perf_counter(), time.process_time()
            if entries:
                known = sum(entry is not None for entry in client.lookup(keys))
            else:
                known = int(client.fetch(keys).sum())
            wall = min(wall, time.perf_counter() - started)
            cpu = min(cpu, time.process_time() - used)
        if known != len(keys):
            raise SystemExit("the store lost entries it acknowledged")
    return len(keys) / wall, len(keys) / cpu


def client_bytes(session: Any, spec: SpaceSpec, keys: list[tuple[int, ...]]
                 ) -> tuple[int, int, int]:
    """Python allocations held by a client that read the whole space: as it arrived, and
    once every one of ``keys`` was looked up in its cache; and the entries it holds."""
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        client = MemoClient(session, spec, preload=True, prefetch=False)
        arrived = tracemalloc.get_traced_memory()[0] - before
        if any(client.peek(key) is None for key in keys):
            raise SystemExit("a client that read the whole space misses a visited key")
        used = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    entries = client.entries
    client.close()
    return arrived, used, entries


def _bytes(folder: Path, db: Path) -> int:
    """Size of the database and its write-ahead log and index files, bytes."""
    return sum(p.stat().st_size for p in folder.glob(db.name + "*"))


def measure(n: int, world: World, args: argparse.Namespace, sessions: tuple[Any, Any],
            tmp: Path) -> dict[str, Any]:
    """Run the workload of ``n`` joints through a fresh store and measure the memo."""
    server_session, session = sessions
    arm = SyntheticArm(world, n)
    if arm.observe(arm.start).hit:
        raise SystemExit(f"the {n}-joint arm collides at its start in world {world.name}")
    spec = space_for(arm)
    programs = initial_programs(args.programs, args.depth, np.random.default_rng(args.seed),
                                pset=synthetic_primitives(n))
    db = tmp / f"memo-{n}.sqlite"
    storage = MemoStorage(db)
    service = MemoService(server_session, storage).start()
    try:
        with MemoClient(session, spec, prefetch=False) as client:
            ran = workload(arm, programs, client)
            visited = [entry.key for entry in client.cached()]
        figures = served_figures(session, spec, visited, args)
        figures["disk_bytes_serving"] = _bytes(tmp, db)
    finally:
        service.close()
        storage.close()
    closed = _bytes(tmp, db)  # the write-ahead log checkpointed into the database
    return {"benchmark": "scaling_dof", "env": world.name, "dof": n,
            "programs": args.programs, "steps": world.steps, "seed": args.seed, **figures,
            "disk_bytes": closed, "disk_bytes_per_entry": closed / figures["entries"],
            **ran, **machine()}


def served_figures(session: Any, spec: SpaceSpec, visited: list[tuple[int, ...]],
                   args: argparse.Namespace) -> dict[str, Any]:
    """What the store and a fresh client report of the space the workload filled."""
    stats = query_stats(session, space=spec.name)["spaces"][spec.name]
    arrived, used, reread = client_bytes(session, spec, visited)
    if not stats["entries"] == len(visited) == reread:
        raise SystemExit(f"entries disagree: store {stats['entries']}, client "
                         f"{len(visited)}, re-read {reread}")
    grid = spec.capacity if spec.capacity <= MAX_GRID else 0  # the client's known-free array
    # the same number of keys (whole batches) at every size, so that only the size differs
    order = np.random.default_rng(args.seed).permutation(len(visited))
    sample = [visited[order[i % len(order)]] for i in range(args.lookup_keys)]
    per_s, per_cpu_s = lookup_rate(session, spec, sample, args.repeats, entries=True)
    fetch_s, fetch_cpu_s = lookup_rate(session, spec, sample, args.repeats, entries=False)
    return {"entries": stats["entries"], "capacity": spec.capacity,
            "memory_used": stats["memory_used"], "recall": stats["recall"],
            "lookups": stats["lookups"], "hits": stats["hits"],
            "client_grid_bytes": grid, "client_bytes": arrived,
            "client_bytes_per_entry": (arrived - grid) / reread, "client_bytes_read": used,
            "client_bytes_per_entry_read": (used - grid) / reread,
            "lookup_keys": len(sample),
            "lookup_keys_per_s": per_s, "lookup_keys_per_cpu_s": per_cpu_s,
            "fetch_keys_per_s": fetch_s, "fetch_keys_per_cpu_s": fetch_cpu_s}


# ------------------------------------------------------------------ figures
def plot(records: list[dict[str, Any]]) -> None:
    dofs = [r["dof"] for r in records]
    env = records[0]["env"]

    def size(axes: Any) -> None:
        axes.plot(dofs, [r["entries"] for r in records], marker="o")
        for r in records:
            axes.annotate(f"{r['memory_used']:.1e} of 60^{r['dof']}", (r["dof"], r["entries"]),
                          textcoords="offset points", xytext=(0, 8), ha="center", fontsize=7)
        axes.set_xticks(dofs)
        axes.set_xlabel("joints (degrees of freedom)")
        axes.set_ylabel("memo entries (distinct configurations)")
        axes.set_ylim(bottom=0, top=1.15 * max(r["entries"] for r in records))

    def rate(axes: Any) -> None:
        axes.plot(dofs, [r["fetch_keys_per_s"] for r in records], marker="o",
                  label="into the client cache (fetch)")
        axes.plot(dofs, [r["lookup_keys_per_s"] for r in records], marker="s",
                  label="an entry built per key (lookup)")
        axes.legend(fontsize=8)
        axes.set_xticks(dofs)
        axes.set_xlabel("joints (degrees of freedom)")
        axes.set_ylabel("store look-ups over zenoh (keys/s)")
        axes.set_ylim(bottom=0)

    programs = records[0]["programs"]
    save_plot("scaling_dof_entries", size,
              f"Memo size vs joints ({programs} random programs, env {env})")
    save_plot("scaling_dof_lookups", rate,
              f"Batched store look-ups of the visited keys vs joints (env {env}, 2 cores)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line per result")
    parser.add_argument("--env", default="B", help="environment: A..E or a .world file")
    parser.add_argument("--dof", type=int, nargs="+", default=[3, 4, 5, 6, 7])
    parser.add_argument("--programs", type=int, default=200, help="random programs per point")
    parser.add_argument("--depth", type=int, default=4, help="depth limit of the programs")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--lookup-keys", type=int, default=4 * MAX_KEYS,
                        help="visited keys asked in the look-up timing (repeated when fewer "
                        "were visited)")
    parser.add_argument("--repeats", type=int, default=5, help="look-up timing repeats")
    parser.add_argument("--plot", action="store_true",
                        help="save docs/img/perf_scaling_dof_{entries,lookups}.png")
    args = parser.parse_args(argv)
    world = load_env(args.env).world
    check_interpreter(world, initial_programs(args.programs, args.depth,
                                              np.random.default_rng(args.seed)))
    endpoint = free_endpoint()
    records = []
    with tempfile.TemporaryDirectory(prefix="evofleet-dof-") as tmp, \
            open_session("router", listen=[endpoint]), \
            open_session("client", connect=[endpoint]) as server_session, \
            open_session("client", connect=[endpoint]) as session:
        for n in args.dof:
            record = rounded(measure(n, world, args, (server_session, session), Path(tmp)))
            emit(record, args.json)
            records.append(record)
    if args.plot:
        plot(records)
    return 0


if __name__ == "__main__":
    sys.exit(main())
