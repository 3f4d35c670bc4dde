"""What a fleet's processes spend before their first job, each in a fresh interpreter.

Three starts, each run ``--repeats`` times as a new ``python -c`` (median CPU time of the child,
``resource.getrusage``, interpreter start included):

* ``worker, grid cached``: a simulated worker's imports (``evofleet.cli``'s worker command
  module and ``workers``) and its first evaluation on the environment, its collision grid in
  the grid cache (as for every run on an environment after the first);
* ``worker, no grid cache``: the same with ``EVOFLEET_CACHE_DIR`` empty (the grid classified);
* ``launcher``: the command line's ``up`` module, the coordinator and its strategy with its
  initial population (what the launcher does before it serves).

Each line also says whether numpy and pymunk were imported.

    python benchmarks/startup.py --json
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import emit, machine, rounded

_REPORT = """
import resource, sys
usage = resource.getrusage(resource.RUSAGE_SELF)
print(usage.ru_utime + usage.ru_stime, 'numpy' in sys.modules, 'pymunk' in sys.modules)
"""

WORKER = """
import evofleet._cmd_fleet, workers
from robot_agents import ArmGeometry, load_world
from schemas import Program
world = load_world({env!r})
source = workers.GeometrySource(ArmGeometry(world))
workers.evaluate(Program.from_text('(IF-OR HitPT Sp (IF Farther Em Wm) Ep)'), source,
                 world.start, world.steps)
""" + _REPORT

LAUNCHER = """
import evofleet._up
from coordinator import GPConfig, SteadyState, CoordinatorService
strategy = SteadyState(GPConfig(), seed=1)
strategy.ask()
""" + _REPORT


def start(script: str, cache: str) -> tuple[float, bool, bool]:
    """CPU time of one fresh interpreter running ``script``, s; numpy and pymunk imported."""
    env = {**os.environ, "EVOFLEET_CACHE_DIR": cache, "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=env, check=True)
    cpu, numpy_imported, pymunk_imported = done.stdout.split()
    return float(cpu), numpy_imported == "True", pymunk_imported == "True"


def measure(name: str, script: str, cache: str, repeats: int) -> dict[str, Any]:
    runs = [start(script, cache) for _ in range(repeats)]
    return rounded({"benchmark": "startup", "start": name, "repeats": repeats,
                    "cpu_ms_median": 1e3 * statistics.median(r[0] for r in runs),
                    "cpu_ms_min": 1e3 * min(r[0] for r in runs),
                    "numpy_imported": runs[-1][1], "pymunk_imported": runs[-1][2],
                    **machine()})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line per result")
    parser.add_argument("--env", default="B", help="environment of the workers (default B)")
    parser.add_argument("--repeats", type=int, default=9, help="fresh interpreters per start")
    args = parser.parse_args(argv)
    worker = WORKER.format(env=args.env)
    with tempfile.TemporaryDirectory() as cache:
        start(worker, cache)  # classifies the grid into this cache
        emit(measure("worker, grid cached", worker, cache, args.repeats), args.json)
    emit(measure("worker, no grid cache", worker, "", args.repeats), args.json)
    emit(measure("launcher", LAUNCHER, "", args.repeats), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
