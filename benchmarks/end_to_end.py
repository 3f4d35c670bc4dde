"""Wall time to a solution: a local evofleet fleet against the DEAP peer, both on two workers.

Each pair runs, one after the other and in alternating order, ``evofleet up --workers 2
--listen auto --json`` and ``benchmarks/peer_deap.py --workers 2`` (a ``multiprocessing.Pool(2)``,
spawn context) as subprocesses, on the same environment with the same seed and evaluation
budget. The wall time is measured around each subprocess, so it includes starting the
processes; each side's own figure (``inner_s``: from its first evaluation request or its pool
start to its end) is reported too. The two GP loops differ (steady state against DEAP's
generations), so the evaluations each needed are reported next to the times.

    python benchmarks/end_to_end.py --json
    python benchmarks/end_to_end.py --env C --pairs 5 --max-evaluations 20000 --batch 32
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


def run_fleet(env: str, seed: int, budget: int, batch: int, runs_dir: Path,
              extra: list[str]) -> dict[str, Any]:
    argv = [sys.executable, "-m", "evofleet.cli", "up", "--workers", "2", "--listen", "auto",
            "--json", "--quiet", "--env", env, "--seed", str(seed), "--max-evaluations",
            str(budget), "--batch", str(batch), "--runs-dir", str(runs_dir), *extra]
    summary, wall = _timed(argv)
    return {"side": "evofleet", "seed": seed, "wall_s": wall, "solved": summary["solved"],
            "evaluations": summary["evaluations"], "inner_s": summary["wall_s"],
            "best_fitness": summary["best_fitness"], "stop_reason": summary["stop_reason"]}


def run_deap(env: str, seed: int, budget: int) -> dict[str, Any]:
    argv = [sys.executable, str(HERE / "peer_deap.py"), "--json", "--env", env, "--seed",
            str(seed), "--workers", "2", "--max-evaluations", str(budget)]
    summary, wall = _timed(argv)
    return {"side": "deap", "seed": seed, "wall_s": wall, "solved": summary["solved"],
            "evaluations": summary["evaluations"], "inner_s": summary["wall_s"],
            "best_fitness": summary["best_fitness"], "stop_reason": summary["stop_reason"]}


def _timed(argv: list[str]) -> tuple[dict[str, Any], float]:
    started = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, timeout=1800, check=False)
    wall = time.perf_counter() - started
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        raise SystemExit(f"{' '.join(argv[:4])} ... failed (exit {done.returncode}):\n"
                         f"{done.stderr[-2000:]}")
    return json.loads(lines[-1]), wall


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line per result")
    parser.add_argument("--env", default="B", help="environment: A..E or a .world file")
    parser.add_argument("--pairs", type=int, default=5, help="runs of each side (default 5)")
    parser.add_argument("--seed", type=int, default=1, help="first seed; pair i uses seed+i")
    parser.add_argument("--max-evaluations", type=int, default=20_000,
                        help="evaluation budget of every run (default 20000)")
    parser.add_argument("--batch", type=int, default=8,
                        help="jobs per worker request of the fleet (default 8, as shipped)")
    parser.add_argument("--plot", action="store_true", help="save docs/img/perf_end_to_end.png")
    parser.add_argument("--fleet-arg", action="append", default=[],
                        help="extra argument for `evofleet up` (repeatable)")
    args = parser.parse_args(argv)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="evofleet-e2e-") as tmp:
        for pair in range(args.pairs):
            seed = args.seed + pair
            sides = [lambda s=seed: run_fleet(args.env, s, args.max_evaluations, args.batch,
                                              Path(tmp), args.fleet_arg),
                     lambda s=seed: run_deap(args.env, s, args.max_evaluations)]
            for side in sides if pair % 2 == 0 else sides[::-1]:
                row = {"benchmark": "end_to_end", "env": args.env, "pair": pair,
                       "budget": args.max_evaluations, **side()}
                row["evals_per_s"] = row["evaluations"] / row["inner_s"]
                rows.append(row)
                emit(rounded(row), args.json)
    emit(rounded(summary(rows, args.env, args.batch)), args.json)
    if args.plot:
        plot(rows, args.env)
    return 0


def plot(rows: list[dict[str, Any]], env: str) -> None:
    def draw(axes: Any) -> None:
        for side, marker in (("evofleet", "o"), ("deap", "s")):
            mine = [r for r in rows if r["side"] == side]
            axes.plot([r["pair"] for r in mine], [r["wall_s"] for r in mine], marker=marker,
                      linestyle="none", label=f"{side} (filled: solved)", fillstyle="none")
            solved = [r for r in mine if r["solved"]]
            axes.plot([r["pair"] for r in solved], [r["wall_s"] for r in solved],
                      marker=marker, linestyle="none", color=axes.lines[-1].get_color())
        pairs = sorted({r["pair"] for r in rows})
        axes.set_xticks(pairs, [str(p) for p in pairs])
        axes.set_xlabel("pair (seed = first seed + pair)")
        axes.set_ylabel("wall time of the run, s")
        axes.set_ylim(bottom=0)
        axes.legend(fontsize=8)

    save_plot("end_to_end", draw, f"Time to a solution, 2 workers each (env {env}, 2 cores)")


def summary(rows: list[dict[str, Any]], env: str, batch: int) -> dict[str, Any]:
    def median(side: str, key: str, solved_only: bool = False) -> float | None:
        values = [r[key] for r in rows if r["side"] == side and (r["solved"] or not solved_only)]
        return statistics.median(values) if values else None

    fleet, deap = median("evofleet", "wall_s"), median("deap", "wall_s")
    record: dict[str, Any] = {"benchmark": "end_to_end", "summary": True, "env": env,
                              "batch": batch, "pairs": len(rows) // 2}
    for side in ("evofleet", "deap"):
        record[f"{side}_median_wall_s"] = median(side, "wall_s")
        record[f"{side}_median_inner_s"] = median(side, "inner_s")
        record[f"{side}_median_evaluations"] = median(side, "evaluations")
        record[f"{side}_median_evals_per_s"] = median(side, "evals_per_s")
        record[f"{side}_solved"] = sum(1 for r in rows if r["side"] == side and r["solved"])
    record["speedup_median_wall"] = deap / fleet if fleet and deap else None
    record["speedup_evals_per_s"] = (record["evofleet_median_evals_per_s"]
                                     / record["deap_median_evals_per_s"])
    return {**record, **machine()}


if __name__ == "__main__":
    sys.exit(main())
