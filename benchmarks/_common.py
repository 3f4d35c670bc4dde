"""Helpers shared by the benchmark scripts: worlds, program sets, timing and JSON output.

Every script prints one JSON line per result with ``--json`` (and a readable line otherwise),
and records the machine it ran on, so that numbers from different runs can be told apart.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import multiprocessing as mp
import os
import platform
import pstats
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robot_agents import World, find_world, parse_world

__all__ = [
    "DOCS_IMG",
    "RUN_FILE",
    "EnvFile",
    "FleetRun",
    "HandlerClock",
    "Timing",
    "add_common_options",
    "emit",
    "load_env",
    "machine",
    "percentile",
    "program_texts",
    "rounded",
    "run_fleet",
    "save_plot",
    "sim_worker_main",
    "start_router",
    "time_calls",
]

DOCS_IMG = Path(__file__).resolve().parent.parent / "docs" / "img"
"""Where the scripts save their plots."""


@dataclass(frozen=True)
class EnvFile:
    """A reaching world together with the text it was parsed from."""

    world: World
    """The parsed world."""
    text: str
    """The file's text (what a coordinator sends to its workers)."""
    path: str
    """Where it was read from."""


def load_env(name_or_path: str) -> EnvFile:
    """A shipped environment (``A``..``E``) or a ``.world`` file."""
    path = find_world(name_or_path)
    text = path.read_text()
    return EnvFile(parse_world(text, name=path.stem, path=str(path)), text, str(path))


def add_common_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="one JSON line per result")
    parser.add_argument("--env", default="A",
                        help="environment: A..E or a path to a .world file (default A)")


def program_texts(count: int, depth: int = 4, seed: int = 2026) -> list[str]:
    """``count`` distinct random programs (grow, root a function) in the seeds' text form."""
    from coordinator import initial_programs

    programs = initial_programs(count, depth, np.random.default_rng(seed))
    return [program.to_text() for program in programs]


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    return {"cpus": os.cpu_count(), "python": platform.python_version(),
            "implementation": platform.python_implementation(), "platform": sys.platform,
            "load_1min": round(os.getloadavg()[0], 2)}


def emit(record: dict[str, Any], as_json: bool) -> None:
    """Print one result: a JSON line, or ``key=value`` pairs for a person."""
    if as_json:
        print(json.dumps(record), flush=True)
        return
    print("  ".join(f"{k}={_short(v)}" for k, v in record.items()), flush=True)


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def percentile(values: Sequence[float], fraction: float) -> float:
    """Nearest-rank percentile (``fraction`` in 0..1) of a non-empty sequence."""
    ordered = sorted(values)
    rank = max(1, math.ceil(fraction * len(ordered)))
    return ordered[rank - 1]


@dataclass(frozen=True)
class Timing:
    """Best and median of repeated timings of one workload."""

    best_s: float
    """Fastest repetition, s."""
    median_s: float
    """Median repetition, s."""
    repeats: int
    """Repetitions measured."""


def time_calls(work: Callable[[], object], repeats: int,
               clock: Callable[[], float] = time.perf_counter) -> Timing:
    """Run ``work`` ``repeats`` times and time each run with ``clock``.

    ``time.process_time`` counts only this process's CPU time, so a single-threaded workload
    measures the same on a machine busy with other work.
    """
    times = []
    for _ in range(repeats):
        started = clock()
        work()
        times.append(clock() - started)
    return Timing(min(times), statistics.median(times), repeats)


def rounded(record: dict[str, Any], digits: int = 4) -> dict[str, Any]:
    """Floats rounded to ``digits`` significant digits, for readable JSON."""
    return {k: (float(f"{v:.{digits}g}") if isinstance(v, float) else v)
            for k, v in record.items()}


# ------------------------------------------------------------------ a fleet on this machine
RUN_FILE = """\
task = "reaching"
env = "{env}"
seed = {seed}
[gp]
population = {population}
max_evaluations = {jobs}
stagnation_generations = 1e9
target_fitness = 2000.0
[dispatch]
max_batch = {max_batch}
checkpoint_s = {checkpoint_s}
linger_s = 0.3
lease_s = 60.0
"""
"""A run that ends only at its evaluation budget (fitness never exceeds 1000)."""


class HandlerClock:
    """Wraps a coordinator handler: call durations, first and last call, optional profile.

    A handler may be served by several threads at once: each has its own profiler (one
    profiler enabled in two threads mixes their call stacks), merged by :attr:`profiler`.
    """

    def __init__(self, handler: Callable[[bytes], bytes], profile: bool = False) -> None:
        self.handler = handler
        self.durations: list[float] = []
        self.first = self.last = 0.0
        self.first_cpu = self.last_cpu = 0.0
        """The process's CPU time (time.process_time) at the first and last call, s."""
        self.profile = profile
        self._profilers: dict[int, cProfile.Profile] = {}

    @property
    def profiler(self) -> pstats.Stats | None:
        """The handler threads' profiles merged (None when not profiling or never called)."""
        profilers = list(self._profilers.values())
        if not profilers:
            return None
        stats = pstats.Stats(profilers[0])
        for other in profilers[1:]:
            stats.add(other)
        return stats

    def __call__(self, payload: bytes) -> bytes:
        started = time.perf_counter()
        self.first_cpu = self.first_cpu or time.process_time()
        profiler = None
        if self.profile:
            profiler = self._profilers.setdefault(threading.get_ident(), cProfile.Profile())
            profiler.enable()
        try:
            return self.handler(payload)
        finally:
            if profiler is not None:
                profiler.disable()
            now = time.perf_counter()
            self.first = self.first or started
            self.last = now
            self.last_cpu = time.process_time()
            self.durations.append(now - started)


def start_router(endpoint: str, log: Path) -> subprocess.Popen[bytes]:
    """``evofleet router`` as a child process, returned once it accepts connections."""
    with open(log, "ab") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "evofleet.cli", "router", "--listen", endpoint],
            stdout=out, stderr=subprocess.STDOUT)
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, int(port)), timeout=0.2):
                return process
        except OSError:
            time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    raise SystemExit(f"the router did not start on {endpoint}; see {log}")


def sim_worker_main(endpoint: str, worker_id: str, batch: int) -> None:
    """A spawned worker process on the ideal simulated arm (as ``evofleet worker``)."""
    from schemas import open_session
    from workers import SimBackend, Worker, WorkerConfig

    with open_session("client", connect=[endpoint]) as session:
        Worker(session, SimBackend(), WorkerConfig(worker_id=worker_id, batch=batch,
                                                   give_up_s=2.0)).run()


@dataclass(frozen=True)
class FleetRun:
    """What one fleet run measured."""

    evaluations: int
    """Results the coordinator accepted."""
    wall_s: float
    """From the first job request to the last result handed in, s."""
    jobs: HandlerClock
    """The coordinator's job-request handler."""
    results: HandlerClock
    """The coordinator's result handler."""
    cpu_s: float = 0.0
    """CPU time of the coordinator's process (all its threads) over the same span, s."""


def run_fleet(run_text: str, tmp: Path, workers: int, target: Callable[..., None],
              args: Callable[[str, int], tuple[Any, ...]], profile: bool = False) -> FleetRun:
    """A router process, the coordinator in this process and ``workers`` spawned workers.

    ``target(*args(endpoint, index))`` is each worker's entry point; the run described by
    ``run_text`` (a TOML run file) is served to its end.
    """
    from coordinator import CoordinatorService, load_run_config
    from schemas import free_endpoint, open_session

    endpoint = free_endpoint()
    router = start_router(endpoint, tmp / "router.log")
    try:
        run_file = tmp / f"run-{time.monotonic_ns()}.toml"
        run_file.write_text(run_text)
        config = load_run_config(run_file, run=f"bench-{run_file.stem}")
        ctx = mp.get_context("spawn")
        with open_session("client", connect=[endpoint]) as session:
            service = CoordinatorService(session, config, tmp / config.run)
            jobs, results = HandlerClock(service._on_jobs, profile), HandlerClock(
                service._on_results, profile)
            service._on_jobs, service._on_results = jobs, results  # type: ignore[method-assign]
            children = [ctx.Process(target=target, args=args(endpoint, i))
                        for i in range(workers)]
            for child in children:
                child.start()
            summary = service.run()
        for child in children:
            child.join(30)
            if child.is_alive():
                child.kill()
                child.join(5)
    finally:
        os.kill(router.pid, signal.SIGTERM)
        router.wait(10)
    return FleetRun(summary["evaluations"], results.last - jobs.first, jobs, results,
                    results.last_cpu - jobs.first_cpu)


def save_plot(name: str, draw: Callable[[Any], None], title: str) -> Path:
    """Draw one figure with ``draw(axes)`` and save it as docs/img/perf_<name>.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(figsize=(6.0, 3.6), dpi=110)
    draw(axes)
    axes.set_title(title, fontsize=10)
    axes.grid(alpha=0.3)
    fig.tight_layout()
    DOCS_IMG.mkdir(parents=True, exist_ok=True)
    path = DOCS_IMG / f"perf_{name}.png"
    fig.savefig(path)
    plt.close(fig)
    return path
