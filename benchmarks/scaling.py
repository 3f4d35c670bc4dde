"""Fleet throughput as the population, the number of workers and the step budget grow.

Each point is one run of a local fleet (a router process, the coordinator in this process,
simulated-arm workers as spawned processes) that ends at its evaluation budget; throughput is
accepted evaluations per second from the first job request to the last result. Three sweeps,
each changing one thing from the base (population 200, 2 workers, batch 8, the world's own
step budget), each drawn as one figure (``--plot``: docs/img/perf_scaling_<sweep>.png).

    python benchmarks/scaling.py --json
    python benchmarks/scaling.py --sweep workers --workers 1 2 4 8 --jobs 5000 --plot
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (
    RUN_FILE,
    emit,
    load_env,
    machine,
    rounded,
    run_fleet,
    save_plot,
    sim_worker_main,
)

SWEEPS = ("population", "workers", "steps")


def point(env_path: str, tmp: Path, population: int, workers: int, batch: int, jobs: int,
          seed: int) -> dict[str, Any]:
    run_text = RUN_FILE.format(env=env_path, seed=seed, population=population, jobs=jobs,
                               max_batch=32, checkpoint_s=2.0)

    def worker_args(endpoint: str, i: int) -> tuple[Any, ...]:
        return endpoint, f"scale-{workers}-{i}", batch

    fleet = run_fleet(run_text, tmp, workers, sim_worker_main, worker_args)
    return {"evaluations": fleet.evaluations, "wall_s": fleet.wall_s,
            "evals_per_s": fleet.evaluations / fleet.wall_s,
            "coordinator_us_per_eval": 1e6 * (sum(fleet.jobs.durations)
                                              + sum(fleet.results.durations))
            / max(fleet.evaluations, 1)}


def with_steps(text: str, steps: int) -> str:
    """The world text with its step budget replaced (or added)."""
    line = f"steps {steps}"
    if re.search(r"^\s*steps\b.*$", text, flags=re.MULTILINE):
        return re.sub(r"^\s*steps\b.*$", line, text, count=1, flags=re.MULTILINE)
    return text.rstrip("\n") + f"\n{line}\n"


def sweep(name: str, args: argparse.Namespace, tmp: Path) -> list[dict[str, Any]]:
    env = load_env(args.env)
    values = {"population": args.population, "workers": args.workers,
              "steps": args.steps}[name]
    records = []
    for value in values:
        settings = {"population": 200, "workers": 2, "steps": env.world.steps}
        settings[name] = value
        world = tmp / f"{env.world.name}-{settings['steps']}.world"
        world.write_text(with_steps(env.text, settings["steps"]))
        measured = point(str(world), tmp, settings["population"], settings["workers"],
                         args.batch, args.jobs, args.seed)
        record = rounded({"benchmark": "scaling", "sweep": name, "env": env.world.name,
                          **settings, "batch": args.batch,
                          **measured, **machine()})
        emit(record, args.json)
        records.append(record)
    return records


def plot(name: str, records: list[dict[str, Any]]) -> None:
    def draw(axes: Any) -> None:
        xs = [r[name] for r in records]
        axes.plot(xs, [r["evals_per_s"] for r in records], marker="o")
        axes.set_xscale("log", base=2)
        axes.set_xticks(xs, [str(x) for x in xs])
        axes.set_xlabel({"population": "population (programs)", "workers": "workers (processes)",
                         "steps": "step budget (motor commands per evaluation)"}[name])
        axes.set_ylabel("evaluations per second")
        axes.set_ylim(bottom=0)

    env = records[0]["env"]
    save_plot(f"scaling_{name}", draw,
              f"Fleet throughput vs {name} (env {env}, 2 cores)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line per result")
    parser.add_argument("--env", default="B", help="environment: A..E or a .world file")
    parser.add_argument("--sweep", choices=SWEEPS, nargs="+", default=list(SWEEPS))
    parser.add_argument("--population", type=int, nargs="+", default=[100, 200, 400, 800, 1600])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--steps", type=int, nargs="+", default=[50, 100, 200, 400, 800])
    parser.add_argument("--batch", type=int, default=8, help="jobs per worker request")
    parser.add_argument("--jobs", type=int, default=1500, help="evaluations per point")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--plot", action="store_true", help="save one figure per sweep")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="evofleet-scaling-") as tmp:
        for name in args.sweep:
            records = sweep(name, args, Path(tmp))
            if args.plot:
                plot(name, records)
    return 0


if __name__ == "__main__":
    sys.exit(main())
