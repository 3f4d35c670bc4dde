"""Jobs per second through the coordinator and zenoh, with an evaluation that costs nothing.

A router runs as its own process, the coordinator (:class:`coordinator.CoordinatorService`) in
this process, and 1..8 workers as spawned processes, each with its own session and a backend
that returns a fitness at once, so that everything measured is dispatch: breeding, leasing,
messages, acknowledgements and the durable result log. The run file gives a budget and no
other way to stop.

Per configuration (workers x batch size) one JSON line: jobs/s, the amortised time per job
(wall time / jobs), the coordinator's time per job inside its two handlers (the result handler
runs in several threads, so this can exceed the wall time), the CPU time per job of the
coordinator's process and of the workers (which other work on the machine inflates less than
wall time), and the workers' round trips per job (ask + hand in, divided by the jobs of the
batch) at p50 and p99. ``--profile`` adds where the coordinator's handler time goes (cProfile of
each handler thread, merged).

    python benchmarks/dispatch.py --json
    python benchmarks/dispatch.py --workers 1 2 4 8 --batch 1 8 32 --jobs 20000 --profile
"""

from __future__ import annotations

import argparse
import io
import itertools
import json
import pstats
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import msgpack

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (
    RUN_FILE,
    FleetRun,
    emit,
    machine,
    percentile,
    rounded,
    run_fleet,
    save_plot,
)

from schemas import Job, JobBatch, Result, open_session
from workers import Backend, Worker, WorkerConfig

SIGN = {"short": -1.0, "long": 1.0}


class InstantBackend(Backend):
    """A backend whose evaluation costs nothing: the fitness is a function of the length.

    ``sign`` -1 favours short programs (the population shrinks: the cheapest messages and
    breeding); +1 favours long ones (it grows to the size limit: the dearest).
    """

    def __init__(self, sign: float = -1.0) -> None:
        self.sign = sign

    def evaluate(self, batch: JobBatch, job: Job) -> Result:
        return Result(job_id=job.job_id, program=job.program,
                      fitness=self.sign * float(len(job.program)))


class TimedSession:
    """A session whose queries are timed: (key kind, seconds, jobs carried) per query."""

    def __init__(self, session: Any) -> None:
        self.session = session
        self.queries: list[tuple[str, float, int]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.session, name)

    def get(self, key: str, **options: Any) -> list[Any]:
        started = time.perf_counter()
        replies = list(self.session.get(key, **options))
        elapsed = time.perf_counter() - started
        if key.endswith("/results"):
            carried = len(msgpack.unpackb(options["payload"])["results"])
            self.queries.append(("results", elapsed, carried))
        elif key.endswith("/jobs"):
            carried = sum(len(msgpack.unpackb(r.ok.payload.to_bytes()).get("jobs", []))
                          for r in replies if r.ok is not None)
            self.queries.append(("jobs", elapsed, carried))
        return replies


def worker_main(endpoint: str, worker_id: str, batch: int, sign: float, out: str) -> None:
    """A spawned worker process: serve until the run is over, then write its round trips."""
    with open_session("client", connect=[endpoint]) as session:
        timed = TimedSession(session)
        started = time.process_time()
        Worker(timed, InstantBackend(sign),  # type: ignore[arg-type]
               WorkerConfig(worker_id=worker_id, batch=batch, give_up_s=2.0)).run()
    Path(out).write_text(json.dumps({"rounds": round_trips(timed.queries),
                                     "cpu_s": time.process_time() - started}))


def round_trips(queries: list[tuple[str, float, int]]) -> list[tuple[float, float, int]]:
    """(ask s, hand-in s, jobs) per batch: each hand-in with the request that brought it."""
    rounds, asked = [], 0.0
    for kind, seconds, jobs in queries:
        if kind == "jobs" and jobs:
            asked = seconds
        elif kind == "results":
            rounds.append((asked, seconds, jobs))
    return rounds


def measure(workers: int, batch: int, jobs: int, population: int, env: str,
            checkpoint_s: float, profile: bool, sizes: str, tmp: Path) -> dict[str, Any]:
    tag = f"w{workers}-b{batch}-{sizes}"
    outs = [tmp / f"{tag}-{i}.json" for i in range(workers)]
    run_text = RUN_FILE.format(env=env, seed=11, population=population, jobs=jobs,
                               max_batch=max(batch, 1), checkpoint_s=checkpoint_s)
    def worker_args(endpoint: str, i: int) -> tuple[Any, ...]:
        return endpoint, f"{tag}-{i}", batch, SIGN[sizes], str(outs[i])

    fleet = run_fleet(run_text, tmp, workers, worker_main, worker_args, profile=profile)
    record = {"programs": sizes, **_record(workers, batch, fleet, outs)}
    if profile:
        evaluations = max(fleet.evaluations, 1)
        record.update(_breakdown(fleet.jobs.profiler, JOBS_PARTS, evaluations))
        record.update(_breakdown(fleet.results.profiler, RESULTS_PARTS, evaluations))
        record["profile"] = {"jobs": _top(fleet.jobs.profiler),
                             "results": _top(fleet.results.profiler)}
    return record


# Where a handler's time goes: (file suffix, function name) whose cumulative time is counted.
JOBS_PARTS = {
    "jobs_total": ("coordinator/_service.py", "_on_jobs"),
    "jobs_breeding": ("coordinator/_strategy.py", "ask"),
    "jobs_selection": ("coordinator/_selection.py", "select"),
    "jobs_variation": ("coordinator/_variation.py", "vary"),
    "jobs_request_decode": ("schemas/_messages.py", "decode"),
    "jobs_batch_encode": ("schemas/_messages.py", "encode"),
}
RESULTS_PARTS = {
    "results_total": ("coordinator/_service.py", "_on_results"),
    "results_decode": ("schemas/_messages.py", "decode"),
    "results_tell": ("coordinator/_strategy.py", "tell"),
    "results_replacement": ("coordinator/_replacement.py", "slot"),
    "results_program_check": ("schemas/_program.py", "from_tokens"),
    "results_log_write": ("coordinator/_checkpoint.py", "write"),
    "results_log_sync": ("coordinator/_checkpoint.py", "sync"),
    "results_fdatasync": ("~", "<built-in method posix.fdatasync>"),
    "results_ack_encode": ("schemas/_messages.py", "encode"),
}


def _breakdown(profiler: pstats.Stats | None, parts: dict[str, tuple[str, str]],
               jobs: int) -> dict[str, float]:
    """Cumulative microseconds per job spent in each part (parts may overlap)."""
    if profiler is None:
        return {}
    stats = profiler.stats  # type: ignore[attr-defined]
    out = {}
    for name, (suffix, function) in parts.items():
        total = sum(ct for (path, _, func), (_, _, _, ct, _) in stats.items()
                    if func == function and path.endswith(suffix))
        out[f"{name}_us_per_job"] = round(1e6 * total / jobs, 1)
    return out


def _record(workers: int, batch: int, fleet: FleetRun, outs: list[Path]) -> dict[str, Any]:
    evaluations, wall = fleet.evaluations, fleet.wall_s
    written = [json.loads(out.read_text()) for out in outs if out.exists()]
    rounds = [r for run in written for r in run["rounds"]]
    per_job = [(ask + hand_in) / n for ask, hand_in, n in rounds if n]
    handler_s = sum(fleet.jobs.durations) + sum(fleet.results.durations)
    return rounded({
        "benchmark": "dispatch", "workers": workers, "batch": batch, "jobs": evaluations,
        "wall_s": wall, "jobs_per_s": evaluations / wall,
        "us_per_job": 1e6 * wall / evaluations,
        "coordinator_us_per_job": 1e6 * handler_s / evaluations,
        # CPU time over the same span, which other work on the machine inflates less
        "coordinator_cpu_us_per_job": 1e6 * fleet.cpu_s / evaluations,
        "workers_cpu_us_per_job": 1e6 * sum(run["cpu_s"] for run in written) / evaluations,
        "jobs_handler_us_p50": 1e6 * percentile(fleet.jobs.durations, 0.5),
        "results_handler_us_p50": 1e6 * percentile(fleet.results.durations, 0.5),
        "round_trip_us_per_job_p50": 1e6 * percentile(per_job, 0.5) if per_job else None,
        "round_trip_us_per_job_p99": 1e6 * percentile(per_job, 0.99) if per_job else None,
        **machine()})


def _top(profiler: pstats.Stats | None, lines: int = 14) -> list[str]:
    if profiler is None:
        return []
    stream = io.StringIO()
    profiler.stream = stream  # type: ignore[attr-defined]
    profiler.sort_stats("tottime").print_stats(lines)
    text = stream.getvalue().splitlines()
    start = next(i for i, line in enumerate(text) if line.strip().startswith("ncalls"))
    return [line.rstrip() for line in text[start:start + lines + 1]]


def wire_costs(sizes: list[int], batch: int = 32) -> list[dict[str, Any]]:
    """Per-job cost of each message step for programs of about ``size`` tokens (no zenoh)."""
    import numpy as np

    from coordinator import grow
    from schemas import REACHING, JobBatch, Program, ResultBatch

    rng = np.random.default_rng(5)
    records = []
    for size in sizes:
        programs: list[Program] = []
        while len(programs) < batch:
            program = grow(REACHING, 17, rng, root_function=True)
            if size // 2 <= len(program) <= size * 2:
                programs.append(program)
        jobs = tuple(Job(f"run.0.{i}", p.tokens) for i, p in enumerate(programs))
        job_batch = JobBatch(run="run", task="reaching", env="A", world="x" * 600, budget=200,
                             lease_s=30.0, jobs=jobs)
        results = ResultBatch(worker="w", results=tuple(
            Result(job_id=j.job_id, program=j.program, fitness=900.0) for j in jobs))
        job_bytes, result_bytes = job_batch.encode(), results.encode()
        raw = msgpack.unpackb(result_bytes)
        steps: dict[str, Callable[[], object]] = {
            "job_batch_encode": job_batch.encode,
            "job_batch_decode": partial(JobBatch.decode, job_bytes),
            "result_batch_encode": results.encode,
            "result_batch_decode": partial(ResultBatch.decode, result_bytes),
            "program_from_tokens": partial(_validate, [p.tokens for p in programs]),
            "msgpack_pack_results": partial(msgpack.packb, raw),
            "msgpack_unpack_results": partial(msgpack.unpackb, result_bytes),
        }
        record: dict[str, Any] = {"benchmark": "wire", "tokens_mean": sum(map(len, programs))
                                  / batch, "batch": batch}
        for name, step in steps.items():
            best = min(_clock(step) for _ in range(5))
            record[f"{name}_us_per_job"] = 1e6 * best / batch
        records.append(rounded(record))
    return records


def _validate(programs: list[tuple[str, ...]]) -> None:
    from schemas import Program

    for tokens in programs:
        Program.from_tokens(tokens)


def _clock(step: Callable[[], object], number: int = 20) -> float:
    started = time.perf_counter()
    for _ in range(number):
        step()
    return (time.perf_counter() - started) / number


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line per result")
    parser.add_argument("--env", default="A", help="world sent with the jobs (default A)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--jobs", type=int, default=2000, help="jobs per configuration")
    parser.add_argument("--population", type=int, default=200)
    parser.add_argument("--checkpoint-s", type=float, default=2.0,
                        help="coordinator checkpoint interval (default 2 s, as shipped)")
    parser.add_argument("--programs", choices=list(SIGN), nargs="+", default=["short"],
                        help="fitness favours short programs (cheap) or long ones (dear)")
    parser.add_argument("--profile", action="store_true",
                        help="add a cProfile of the coordinator's handlers")
    parser.add_argument("--plot", action="store_true", help="save docs/img/perf_dispatch.png")
    parser.add_argument("--wire-sizes", type=int, nargs="*", default=[10, 50, 150],
                        help="program sizes of the message cost table (tokens; none: skip)")
    args = parser.parse_args(argv)
    for record in wire_costs(args.wire_sizes):
        emit(record, args.json)
    records = []
    with tempfile.TemporaryDirectory(prefix="evofleet-dispatch-") as tmp:
        for sizes, workers, batch in itertools.product(args.programs, args.workers, args.batch):
            record = measure(workers, batch, args.jobs, args.population, args.env,
                             args.checkpoint_s, args.profile, sizes, Path(tmp))
            profile = record.pop("profile", None)
            emit(record, args.json)
            records.append(record)
            for handler, lines in (profile or {}).items():
                print(f"# {handler} handler", *lines, sep="\n", file=sys.stderr)
    if args.plot:
        plot(records)
    return 0


def plot(records: list[dict[str, Any]]) -> None:
    def draw(axes: Any) -> None:
        for sizes, batch in sorted({(r["programs"], r["batch"]) for r in records}):
            rows = sorted((r["workers"], r["us_per_job"]) for r in records
                          if r["batch"] == batch and r["programs"] == sizes)
            axes.plot(*zip(*rows, strict=True), marker="o", label=f"batch {batch}, {sizes}")
        axes.axhline(100, color="grey", linestyle="--", linewidth=1, label="100 us target")
        axes.set_xlabel("workers (processes)")
        axes.set_ylabel("wall time per job, us")
        axes.set_yscale("log")
        axes.legend(fontsize=8)

    save_plot("dispatch", draw, "Dispatch with an instant evaluation (2 cores)")


if __name__ == "__main__":
    sys.exit(main())
