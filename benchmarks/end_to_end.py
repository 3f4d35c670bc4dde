"""Wall time to a solution: a local evofleet fleet against the DEAP peer, both on two workers.

Each pair runs, one after the other and in alternating order, ``evofleet up --workers 2
--listen auto --json`` and ``benchmarks/peer_deap.py --workers 2`` (a ``multiprocessing.Pool(2)``,
spawn context) as subprocesses, on the same environment with the same seed and evaluation
budget. Two times are taken from outside each subprocess, so both include starting the
processes: ``result_s`` when its result line appears on stdout (the fleet prints it before it
draws the fitness curve and lets its workers go) and ``wall_s`` when it has exited. Each
side's own figure (``inner_s``: from its coordinator's or its pool's start to its end) is
reported too. The two GP loops differ (steady state against DEAP's generations), so the
evaluations each needed are reported next to the times. Every environment is summarised on
its own: by default B (start-up dominates) and E (evaluations dominate).

    python benchmarks/end_to_end.py --json
    python benchmarks/end_to_end.py --envs E --population 800 --max-evaluations 40000
    python benchmarks/end_to_end.py --envs C --pairs 5 --max-evaluations 20000 --batch 8
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import emit, machine, rounded, save_plot

HERE = Path(__file__).resolve().parent


def run_fleet(env: str, seed: int, budget: int, population: int, batch: int | None,
              runs_dir: Path, extra: list[str]) -> dict[str, Any]:
    argv = [sys.executable, "-m", "evofleet.cli", "up", "--workers", "2", "--listen", "auto",
            "--json", "--quiet", "--env", env, "--seed", str(seed), "--max-evaluations",
            str(budget), "--population", str(population), "--runs-dir", str(runs_dir),
            *([] if batch is None else ["--batch", str(batch)]), *extra]
    summary, result_s, wall = _timed(argv)
    return {"side": "evofleet", "seed": seed, "result_s": result_s, "wall_s": wall,
            "solved": summary["solved"],
            "evaluations": summary["evaluations"], "inner_s": summary["wall_s"],
            "best_fitness": summary["best_fitness"], "stop_reason": summary["stop_reason"]}


def run_deap(env: str, seed: int, budget: int, population: int) -> dict[str, Any]:
    argv = [sys.executable, str(HERE / "peer_deap.py"), "--json", "--env", env, "--seed",
            str(seed), "--workers", "2", "--max-evaluations", str(budget), "--population",
            str(population)]
    summary, result_s, wall = _timed(argv)
    return {"side": "deap", "seed": seed, "result_s": result_s, "wall_s": wall,
            "solved": summary["solved"],
            "evaluations": summary["evaluations"], "inner_s": summary["wall_s"],
            "best_fitness": summary["best_fitness"], "stop_reason": summary["stop_reason"]}


def _timed(argv: list[str]) -> tuple[dict[str, Any], float, float]:
    """Run ``argv``; its summary, the wall time to that line on stdout and to the exit."""
    with tempfile.TemporaryFile("w+") as errors:
        started = time.perf_counter()
        with subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=errors,
                              text=True) as process:
            assert process.stdout is not None
            lines, result_at = [], None
            for line in process.stdout:
                if line.startswith("{"):
                    lines.append(line)
                    result_at = time.perf_counter() - started
            process.wait(1800)
        wall = time.perf_counter() - started
        errors.seek(0)
        stderr = errors.read()
    if process.returncode != 0 or not lines or result_at is None:
        raise SystemExit(f"{' '.join(argv[:4])} ... failed (exit {process.returncode}):\n"
                         f"{stderr[-2000:]}")
    return json.loads(lines[-1]), result_at, wall


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line per result")
    parser.add_argument("--envs", nargs="+", default=["B", "E"],
                        help="environments, each compared on its own (default: B E, an easy "
                        "one where start-up dominates and a hard one where evaluations do)")
    parser.add_argument("--pairs", type=int, default=5,
                        help="runs of each side per environment (default 5)")
    parser.add_argument("--seed", type=int, default=1, help="first seed; pair i uses seed+i")
    parser.add_argument("--max-evaluations", type=int, default=20_000,
                        help="evaluation budget of every run (default 20000)")
    parser.add_argument("--population", type=int, default=200,
                        help="population of both sides (default 200, Table 3's); a larger "
                        "one makes runs longer")
    parser.add_argument("--batch", type=int,
                        help="jobs per worker request of the fleet (default: as shipped, "
                        "32 for a simulated fleet)")
    parser.add_argument("--plot", action="store_true", help="save docs/img/perf_end_to_end.png")
    parser.add_argument("--fleet-arg", action="append", default=[],
                        help="extra argument for `evofleet up` (repeatable)")
    args = parser.parse_args(argv)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="evofleet-e2e-") as tmp:
        for env in args.envs:
            mine = _pairs(args, env, Path(tmp))
            emit(rounded(summary(mine, env, args.batch)), args.json)
            rows += mine
    if args.plot:
        plot(rows, args.envs)
    return 0


def _pairs(args: argparse.Namespace, env: str, runs_dir: Path) -> list[dict[str, Any]]:
    """``args.pairs`` runs of each side on ``env``, alternating which goes first."""
    rows = []
    for pair in range(args.pairs):
        seed = args.seed + pair
        sides = [lambda s=seed: run_fleet(env, s, args.max_evaluations, args.population,
                                          args.batch, runs_dir, args.fleet_arg),
                 lambda s=seed: run_deap(env, s, args.max_evaluations, args.population)]
        for side in sides if pair % 2 == 0 else sides[::-1]:
            row = {"benchmark": "end_to_end", "env": env, "pair": pair,
                   "budget": args.max_evaluations, "population": args.population, **side()}
            row["evals_per_s"] = row["evaluations"] / row["inner_s"]
            rows.append(row)
            emit(rounded(row), args.json)
    return rows


def plot(rows: list[dict[str, Any]], envs: list[str]) -> None:
    def draw(axes: Any) -> None:
        for (side, marker), env in ((s, e) for s in (("evofleet", "o"), ("deap", "s"))
                                    for e in envs):
            mine = [r for r in rows if r["side"] == side and r["env"] == env]
            x = [envs.index(env) * (len(mine) + 1) + r["pair"] for r in mine]
            axes.plot(x, [r["result_s"] for r in mine], marker=marker, linestyle="none",
                      label=f"{side} env {env}")
        axes.set_xlabel("run (pairs of each environment side by side; seed = 1 + pair)")
        axes.set_ylabel("wall time to the result, s")
        axes.set_ylim(bottom=0)
        axes.legend(fontsize=8)

    save_plot("end_to_end", draw, "Time to a solution, 2 workers each (2 cores)")


def summary(rows: list[dict[str, Any]], env: str, batch: int | None) -> dict[str, Any]:
    def median(side: str, key: str) -> float | None:
        values = [r[key] for r in rows if r["side"] == side]
        return statistics.median(values) if values else None

    record: dict[str, Any] = {"benchmark": "end_to_end", "summary": True, "env": env,
                              "batch": batch or "default", "population": rows[0]["population"],
                              "pairs": len(rows) // 2}
    for side in ("evofleet", "deap"):
        for key in ("result_s", "wall_s", "inner_s", "evaluations", "evals_per_s"):
            record[f"{side}_median_{key}"] = median(side, key)
        record[f"{side}_solved"] = sum(1 for r in rows if r["side"] == side and r["solved"])
    for key in ("result_s", "wall_s", "evals_per_s"):
        fleet, deap = record[f"evofleet_median_{key}"], record[f"deap_median_{key}"]
        ratio = fleet / deap if key == "evals_per_s" else deap / fleet
        record[f"speedup_{key}"] = ratio if fleet and deap else None
    return {**record, **machine()}


if __name__ == "__main__":
    sys.exit(main())
