"""Jobs per second through the coordinator and zenoh, with an evaluation that costs nothing.

A router runs as its own process, the coordinator (:class:`coordinator.CoordinatorService`) in
this process, and 1..8 workers as spawned processes, each with its own session and a backend
that returns a fitness at once, so that everything measured is dispatch: breeding, leasing,
messages, acknowledgements and the durable result log. The run file gives a budget and no
other way to stop.

Per configuration (workers x batch size) one JSON line: jobs/s, the amortised time per job
(wall time / jobs), the coordinator's time per job inside its two handlers, and the workers'
round trips per job (ask + hand in, divided by the jobs of the batch) at p50 and p99.
``--profile`` adds where the coordinator's handler time goes (cProfile of each handler thread).

    python benchmarks/dispatch.py --json
    python benchmarks/dispatch.py --workers 1 2 4 8 --batch 1 8 32 --jobs 20000 --profile
"""

from __future__ import annotations

import argparse
import cProfile
import io
import itertools
import json
import multiprocessing as mp
import os
import pstats
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import emit, machine, percentile, rounded

from coordinator import CoordinatorService, load_run_config
from schemas import Job, JobBatch, Result, free_endpoint, open_session
from workers import Backend, Worker, WorkerConfig

SIGN = {"short": -1.0, "long": 1.0}
RUN_FILE = """\
task = "reaching"
env = "{env}"
seed = 11
[gp]
population = {population}
max_evaluations = {jobs}
stagnation_generations = 1e9
[dispatch]
max_batch = {max_batch}
checkpoint_s = {checkpoint_s}
linger_s = 0.3
lease_s = 60.0
"""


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


class TimedWorker(Worker):
    """A worker that records the round trip of each request and each hand-in."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rounds: list[tuple[float, float, int]] = []  # (ask s, hand-in s, jobs)
        self._asked = 0.0

    def _ask(self) -> list[JobBatch] | None:
        started = time.perf_counter()
        batches = super()._ask()
        self._asked = time.perf_counter() - started
        return batches

    def _hand_in(self, run: str, results: list[Result]) -> None:
        started = time.perf_counter()
        super()._hand_in(run, results)
        self.rounds.append((self._asked, time.perf_counter() - started, len(results)))


def worker_main(endpoint: str, worker_id: str, batch: int, sign: float, out: str) -> None:
    """A spawned worker process: serve until the run is over, then write its round trips."""
    with open_session("client", connect=[endpoint]) as session:
        worker = TimedWorker(session, InstantBackend(sign),
                             WorkerConfig(worker_id=worker_id, batch=batch, give_up_s=2.0))
        worker.run()
    Path(out).write_text(json.dumps(worker.rounds))


class HandlerClock:
    """Wraps a coordinator handler: call durations, first and last call, optional profile."""

    def __init__(self, handler: Callable[[bytes], bytes], profile: bool) -> None:
        self.handler = handler
        self.durations: list[float] = []
        self.first = self.last = 0.0
        self.profiler = cProfile.Profile() if profile else None

    def __call__(self, payload: bytes) -> bytes:
        started = time.perf_counter()
        if self.profiler is not None:
            self.profiler.enable()
        try:
            return self.handler(payload)
        finally:
            if self.profiler is not None:
                self.profiler.disable()
            now = time.perf_counter()
            self.first = self.first or started
            self.last = now
            self.durations.append(now - started)


def start_router(endpoint: str, log: Path) -> subprocess.Popen[bytes]:
    process = subprocess.Popen(
        [sys.executable, "-m", "evofleet.cli", "router", "--listen", endpoint],
        stdout=open(log, "ab"), stderr=subprocess.STDOUT)  # noqa: SIM115 - child owns it
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    import socket

    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, int(port)), timeout=0.2):
                return process
        except OSError:
            time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    raise SystemExit(f"router did not start on {endpoint}; see {log}")


def measure(workers: int, batch: int, jobs: int, population: int, env: str,
            checkpoint_s: float, profile: bool, sizes: str, tmp: Path) -> dict[str, Any]:
    endpoint = free_endpoint()
    router = start_router(endpoint, tmp / "router.log")
    try:
        record = _measure(endpoint, workers, batch, jobs, population, env, checkpoint_s,
                          profile, SIGN[sizes], tmp)
        return {"programs": sizes, **record}
    finally:
        os.kill(router.pid, signal.SIGTERM)
        router.wait(10)


def _measure(endpoint: str, workers: int, batch: int, jobs: int, population: int, env: str,
             checkpoint_s: float, profile: bool, sign: float, tmp: Path) -> dict[str, Any]:
    tag = f"w{workers}-b{batch}-{'long' if sign > 0 else 'short'}"
    run_file = tmp / f"{tag}.toml"
    run_file.write_text(RUN_FILE.format(env=env, population=population, jobs=jobs,
                                        max_batch=max(batch, 1), checkpoint_s=checkpoint_s))
    config = load_run_config(run_file, run=f"dispatch-{tag}-{os.getpid()}")
    ctx = mp.get_context("spawn")
    outs = [tmp / f"{tag}-{i}.json" for i in range(workers)]
    with open_session("client", connect=[endpoint]) as session:
        service = CoordinatorService(session, config, tmp / config.run)
        jobs_clock = HandlerClock(service._on_jobs, profile)
        results_clock = HandlerClock(service._on_results, profile)
        service._on_jobs, service._on_results = jobs_clock, results_clock  # type: ignore
        children = [ctx.Process(target=worker_main,
                                args=(endpoint, f"{tag}-{i}", batch, sign, str(outs[i])))
                    for i in range(workers)]
        for child in children:
            child.start()
        summary = service.run()
    for child in children:
        child.join(30)
        if child.is_alive():
            child.kill()
    record = _record(workers, batch, summary["evaluations"], jobs_clock, results_clock, outs)
    if profile:
        evaluations = max(summary["evaluations"], 1)
        record.update(_breakdown(jobs_clock.profiler, JOBS_PARTS, evaluations))
        record.update(_breakdown(results_clock.profiler, RESULTS_PARTS, evaluations))
        record["profile"] = {"jobs": _top(jobs_clock.profiler), "results":
                             _top(results_clock.profiler)}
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
    "results_log_append": ("coordinator/_checkpoint.py", "append"),
    "results_fdatasync": ("~", "<built-in method posix.fdatasync>"),
    "results_ack_encode": ("schemas/_messages.py", "encode"),
}


def _breakdown(profiler: cProfile.Profile | None, parts: dict[str, tuple[str, str]],
               jobs: int) -> dict[str, float]:
    """Cumulative microseconds per job spent in each part (parts may overlap)."""
    if profiler is None:
        return {}
    stats = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    out = {}
    for name, (suffix, function) in parts.items():
        total = sum(ct for (path, _, func), (_, _, _, ct, _) in stats.items()
                    if func == function and path.endswith(suffix))
        out[f"{name}_us_per_job"] = round(1e6 * total / jobs, 1)
    return out


def _record(workers: int, batch: int, evaluations: int, jobs_clock: HandlerClock,
            results_clock: HandlerClock, outs: list[Path]) -> dict[str, Any]:
    wall = results_clock.last - jobs_clock.first
    rounds = [r for out in outs if out.exists() for r in json.loads(out.read_text())]
    per_job = [(ask + hand_in) / n for ask, hand_in, n in rounds if n]
    handler_s = sum(jobs_clock.durations) + sum(results_clock.durations)
    return rounded({
        "benchmark": "dispatch", "workers": workers, "batch": batch, "jobs": evaluations,
        "wall_s": wall, "jobs_per_s": evaluations / wall,
        "us_per_job": 1e6 * wall / evaluations,
        "coordinator_us_per_job": 1e6 * handler_s / evaluations,
        "jobs_handler_us_p50": 1e6 * percentile(jobs_clock.durations, 0.5),
        "results_handler_us_p50": 1e6 * percentile(results_clock.durations, 0.5),
        "round_trip_us_per_job_p50": 1e6 * percentile(per_job, 0.5) if per_job else None,
        "round_trip_us_per_job_p99": 1e6 * percentile(per_job, 0.99) if per_job else None,
        **machine()})


def _top(profiler: cProfile.Profile | None, lines: int = 14) -> list[str]:
    if profiler is None:
        return []
    stream = io.StringIO()
    pstats.Stats(profiler, stream=stream).sort_stats("tottime").print_stats(lines)
    text = stream.getvalue().splitlines()
    start = next(i for i, line in enumerate(text) if line.strip().startswith("ncalls"))
    return [line.rstrip() for line in text[start:start + lines + 1]]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line per result")
    parser.add_argument("--env", default="A", help="world sent with the jobs (default A)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--jobs", type=int, default=3000, help="jobs per configuration")
    parser.add_argument("--population", type=int, default=200)
    parser.add_argument("--checkpoint-s", type=float, default=2.0,
                        help="coordinator checkpoint interval (default 2 s, as shipped)")
    parser.add_argument("--programs", choices=list(SIGN), nargs="+", default=["short"],
                        help="fitness favours short programs (cheap) or long ones (dear)")
    parser.add_argument("--profile", action="store_true",
                        help="add a cProfile of the coordinator's handlers")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="evofleet-dispatch-") as tmp:
        for sizes, workers, batch in itertools.product(args.programs, args.workers, args.batch):
            record = measure(workers, batch, args.jobs, args.population, args.env,
                             args.checkpoint_s, args.profile, sizes, Path(tmp))
            profile = record.pop("profile", None)
            emit(record, args.json)
            for handler, lines in (profile or {}).items():
                print(f"# {handler} handler", *lines, sep="\n", file=sys.stderr)
    return 0


if __name__ == "__main__":
    threading.current_thread().name = "dispatch"
    sys.exit(main())
