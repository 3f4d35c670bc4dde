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
import signal
import socket
import statistics
import subprocess
import sys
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
    "apply_proposed_fixes",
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
    """Wraps a coordinator handler: call durations, first and last call, optional profile."""

    def __init__(self, handler: Callable[[bytes], bytes], profile: bool = False) -> None:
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


def sim_worker_main(endpoint: str, worker_id: str, batch: int, what_if: bool = False) -> None:
    """A spawned worker process on the ideal simulated arm (as ``evofleet worker``)."""
    from schemas import open_session
    from workers import SimBackend, Worker, WorkerConfig

    if what_if:
        apply_proposed_fixes()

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
    return FleetRun(summary["evaluations"], results.last - jobs.first, jobs, results)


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


# ------------------------------------------------------------------ what if
def apply_proposed_fixes() -> list[str]:
    """Patch in, at run time, the changes docs/performance.md proposes outside benchmarks/.

    Each keeps its function's results (bytes, programs, selected indices, errors) and only
    removes work: one validation pass with a local arity table, message dicts built without
    ``dataclasses.asdict`` (which deep-copies every token), tournaments over the drawn
    contestants instead of a numpy copy of the whole population, and no recursive walk
    through lists of strings. For ``--what-if`` runs only; returns what was patched.
    """
    import dataclasses

    import coordinator._replacement as replacement
    import coordinator._selection as selection
    import schemas._messages as messages
    import schemas._program as program
    import schemas._wire as wire

    patched = []
    original_from_tokens = program.Program.from_tokens.__func__  # type: ignore[attr-defined]

    def from_tokens(cls: Any, tokens: Any, pset: Any = program.REACHING) -> Any:
        if isinstance(tokens, (list, tuple)) and 0 < len(tokens) <= program.MAX_PROGRAM_TOKENS:
            arity, slots = pset._arity, 1
            open_children: list[int] = []
            for token in tokens:
                children = arity.get(token) if type(token) is str else None
                if children is None or not slots or len(open_children) >= \
                        program.MAX_PROGRAM_DEPTH:
                    break
                slots += children - 1
                if children:
                    open_children.append(children)
                    continue
                while open_children:
                    open_children[-1] -= 1
                    if open_children[-1]:
                        break
                    open_children.pop()
            else:
                if not slots:
                    return cls(tuple(tokens), pset)
        return original_from_tokens(cls, tokens, pset)  # raises the precise error

    program.Program.from_tokens = classmethod(from_tokens)  # type: ignore[method-assign, assignment]
    patched.append("Program.from_tokens: one pass, local arity table")

    def shallow(obj: Any) -> dict[str, Any]:
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}

    def job_batch_encode(self: Any) -> bytes:
        return wire.pack(self.TYPE, {**shallow(self), "jobs": [
            {"job_id": j.job_id, "program": list(j.program)} for j in self.jobs]})

    def result_batch_encode(self: Any) -> bytes:
        return wire.pack(self.TYPE, {"worker": self.worker, "results": [
            {**shallow(r), "program": list(r.program)} for r in self.results]})

    messages.JobBatch.encode = job_batch_encode  # type: ignore[method-assign]
    messages.ResultBatch.encode = result_batch_encode  # type: ignore[method-assign]
    patched.append("JobBatch/ResultBatch.encode: no dataclasses.asdict")

    def select(self: Any, fitnesses: Any, rng: Any) -> int:
        if not len(fitnesses):
            raise ValueError("cannot select from an empty population; evaluate some first")
        best, *others = rng.integers(len(fitnesses), size=self.size).tolist()
        for index in others:
            if fitnesses[index] > fitnesses[best]:
                best = index
        return int(best)

    def slot(self: Any, fitnesses: Any, child_fitness: float, rng: Any) -> int | None:
        if not len(fitnesses):
            return None
        loser, *others = rng.integers(len(fitnesses), size=self.size).tolist()
        for index in others:
            if fitnesses[index] < fitnesses[loser]:
                loser = index
        return loser if child_fitness >= fitnesses[loser] else None

    selection.Tournament.select = select  # type: ignore[method-assign]
    replacement.InverseTournament.slot = slot  # type: ignore[method-assign]
    patched.append("Tournament.select / InverseTournament.slot: no numpy copy")

    original_nesting = wire._check_nesting

    def check_nesting(value: Any, depth: int) -> None:
        if depth + 2 > wire._MAX_NESTING:
            original_nesting(value, depth)
        elif isinstance(value, dict):
            for item in value.values():
                check_nesting(item, depth + 1)
        elif isinstance(value, list) and not all(type(item) is str for item in value):
            for item in value:
                check_nesting(item, depth + 1)

    wire._check_nesting = check_nesting
    patched.append("_check_nesting: lists of strings in one pass")
    return patched
