"""Load: many simulated workers on loopback against one coordinator and one memo store.

    python benchmarks/load.py --json [--workers 32] [--budget 4000] [--no-memo]

Every component is its own process. Prints one JSON line: errors (error replies and error log
lines), lost and doubled results (coordinator's ledger against the workers' records), jobs/s,
and p50/p99 job latency (from a batch's arrival at a worker to its acknowledgement).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from evofleet._processfleet import ProcessFleet


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--workers", type=int, default=32)
    parser.add_argument("--budget", type=int, default=4000, help="evaluations of the run")
    parser.add_argument("--steps", type=int, default=200, help="step budget per evaluation")
    parser.add_argument("--no-memo", action="store_true", help="plain simulated workers")
    parser.add_argument("--json", action="store_true", help="JSON line (the default)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fleet = ProcessFleet(Path(tmp), budget=args.budget, steps=args.steps, population=200,
                             run="load")
        try:
            row = _run(fleet, args)
        finally:
            fleet.close()
    print(json.dumps(row))
    return 0 if row["errors"] == 0 and row["lost"] == 0 and row["inserted_twice"] == 0 else 1


def _run(fleet: ProcessFleet, args: argparse.Namespace) -> dict[str, object]:
    fleet.start_router()
    if not args.no_memo:
        fleet.start_memo()
    fleet.start_coordinator()
    started = time.monotonic()
    for index in range(args.workers):
        extra = () if args.no_memo else fleet.memo_worker_args(f"w{index}")
        fleet.start_worker(f"w{index}", *extra)
    summary = fleet.summary(timeout=1800)
    wall = time.monotonic() - started
    counts = fleet.ledger_counts(summary)
    rows = [json.loads(line) for path in fleet.records if path.exists()
            for line in path.read_text().splitlines() if line]
    latencies = [row["batch_latency_s"] for row in rows if row["ack"] == "accepted"]
    log_errors = sum(path.read_text().count(" ERROR ")
                     for path in fleet.workdir.glob("*.log"))
    return {"workers": args.workers, "memo": not args.no_memo, "budget": args.budget,
            "evaluations": summary["evaluations"], "wall_s": round(wall, 2),
            "jobs_per_s": round(summary["evaluations"] / wall, 1),
            "latency_p50_ms": round(1e3 * statistics.median(latencies), 2),
            "latency_p99_ms": round(1e3 * _percentile(latencies, 0.99), 2),
            "errors": summary["rejected"] + log_errors, "rejected": summary["rejected"],
            "error_log_lines": log_errors, "lost": counts["lost"],
            "inserted_twice": counts["inserted_twice"], "late": summary["late"],
            "duplicates": summary["duplicates"], "requeued": summary["requeued"]}


if __name__ == "__main__":
    sys.exit(main())
