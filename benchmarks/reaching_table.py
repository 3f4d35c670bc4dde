"""Solved counts and generations per environment, each run a whole local fleet.

    python benchmarks/reaching_table.py --json [--envs A,B,C,D,E] [--seeds 10] [--workers 2]

Runs ``evofleet up --task reaching --env E --workers W --seed S --json`` for every environment and
seed, prints each run's summary line, then one summary line per environment (solved, median
generation-equivalents of the solved runs and of all runs) and a markdown table on stderr.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from typing import Any


def run_one(env: str, seed: int, workers: int, runs_dir: str, extra: list[str]) -> dict[str, Any]:
    command = [sys.executable, "-m", "evofleet.cli", "up", "--task", "reaching", "--env", env,
               "--workers", str(workers), "--seed", str(seed), "--json", "--quiet",
               "--listen", "auto", "--runs-dir", runs_dir, *extra]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        return {"env": env, "seed": seed, "error": done.stderr.strip()[-500:]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def summarise(env: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if "error" not in r]
    solved = [r for r in ok if r["solved"]]
    return {"summary": True, "env": env, "runs": len(rows), "errors": len(rows) - len(ok),
            "solved": len(solved),
            "median_generations_solved": statistics.median(r["generations"] for r in solved)
            if solved else None,
            "median_generations_all": statistics.median(r["generations"] for r in ok)
            if ok else None,
            "median_evaluations_solved": statistics.median(r["evaluations"] for r in solved)
            if solved else None,
            "median_wall_s": statistics.median(r["wall_s"] for r in ok) if ok else None}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--envs", default="A,B,C,D,E")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", action="store_true", help="JSON lines (the default)")
    parser.add_argument("extra", nargs="*", help="more `evofleet up` options after --")
    args = parser.parse_args()
    summaries = []
    with tempfile.TemporaryDirectory() as runs_dir:
        for env in args.envs.split(","):
            rows = []
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                row = run_one(env, seed, args.workers, runs_dir, args.extra)
                print(json.dumps(row), flush=True)
                rows.append(row)
            summaries.append(summarise(env, rows))
            print(json.dumps(summaries[-1]), flush=True)
    print("| env | solved | median gen-equiv. (solved) | median gen-equiv. (all) | median wall s |",
          file=sys.stderr)
    print("|---|---|---|---|---|", file=sys.stderr)
    for s in summaries:
        print(f"| {s['env']} | {s['solved']}/{s['runs']} | {s['median_generations_solved']} | "
              f"{s['median_generations_all']} | {s['median_wall_s']} |", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
