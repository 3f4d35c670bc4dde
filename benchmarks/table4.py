"""Table 4 of seed 000 from the real fleet: on-line GP through the memo store, A-E, many seeds.

Each run is ``evofleet up --task reaching --env ENV --online --seed S --json --listen auto
--quiet`` in a subprocess (router, memo store, coordinator and workers as processes, the ideal
arm standing in for the physical one, 1 s of robot time a physical or sync move); every figure
comes from the summary's ``memo`` object, i.e. from the store's own statistics:

* actual time = robot time + compute time, h; estimated time without the memo (every look-up a
  physical move), h; speed-up = estimated / actual; recall = hits / look-ups, %; memory used =
  entries / capacity, %; as in the seed's Table 4;
* the lower bound of a run's robot moves: one physical observation per distinct configuration
  the run needed. A run's store starts empty and a configuration enters it only by being
  observed, which happens exactly when a program needs it and the memo does not know it (sync
  moves only pass configurations known already), so the space's ``entries`` is that number;
  ``moves_over_lower_bound`` = (physical + sync moves) / entries.

Prints one JSON line per run, then one per environment (means over the seeds) and the average;
``--write-docs`` puts the markdown table under "## Table 4 — memoized function" in
docs/results.md beside the paper's numbers (only that section is replaced).

    python benchmarks/table4.py                         # A-E, seeds 1-5, two runs at a time
    python benchmarks/table4.py --seeds 10 --jobs 1 --memo-entry step
    python benchmarks/table4.py --envs C D --seeds 3 --write-docs
    python benchmarks/table4.py --from line.jsonl step.jsonl --write-docs   # no runs
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results.md"
HEADING = "## Table 4 — memoized function"
PAPER = {  # seed 000, Table 4: actual h, estimated h, speed-up, recall %, memory used %
    "A": (0.51, 5.00, 9.64, 89.52, 0.90), "B": (0.64, 6.33, 7.80, 85.65, 1.13),
    "C": (1.19, 25.32, 20.93, 94.82, 2.20), "D": (1.28, 132.68, 59.09, 93.45, 2.31),
    "E": (0.93, 34.81, 17.18, 81.91, 1.79), "avg": (0.91, 40.83, 22.93, 89.07, 1.67),
}
TARGETS = {"speedup": 50.0, "moves_over_lower_bound": 1.25, "memory_used_pct": 3.0}
"""What the project aims at: mean speed-up at least, robot moves over the lower bound and
memory used at most."""
COLUMNS = ("actual_h", "estimated_h", "speedup", "recall_pct", "memory_used_pct")
EXTRA = ("lower_bound", "physical_moves", "sync_moves", "moves_over_lower_bound", "evaluations")


def run_one(env: str, seed: int, args: argparse.Namespace, runs_dir: Path) -> dict[str, Any]:
    command = [sys.executable, "-m", "evofleet.cli", "up", "--task", "reaching", "--env", env,
               "--online", "--seed", str(seed), "--json", "--listen", "auto", "--quiet",
               "--runs-dir", str(runs_dir), "--workers", str(args.workers),
               "--memo-entry", args.memo_entry, "--move-s", str(args.move_s),
               "--run", f"t4-{env}-s{seed}"]
    if args.population:
        command += ["--population", str(args.population)]
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT,
                          timeout=args.timeout)
    wall = time.perf_counter() - started
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        raise RuntimeError(f"evofleet up (env {env}, seed {seed}) failed with exit "
                           f"{done.returncode}: {done.stderr[-2000:]}")
    return record_of(env, seed, json.loads(lines[-1]), wall, args)


def record_of(env: str, seed: int, summary: dict[str, Any], wall: float,
              args: argparse.Namespace) -> dict[str, Any]:
    memo = summary["memo"]
    moves = memo["physical_moves"] + memo["sync_moves"]
    return {
        "env": env, "seed": seed, "memo_entry": args.memo_entry, "workers": args.workers,
        "solved": summary["solved"], "stop_reason": summary["stop_reason"],
        "evaluations": summary["evaluations"], "generations": summary["generations"],
        "population": summary["population"], "move_s": args.move_s,
        "actual_h": memo["actual_time_s"] / 3600.0,
        "estimated_h": memo["estimated_time_without_memo_s"] / 3600.0,
        "speedup": memo["speedup"], "recall_pct": 100.0 * memo["recall"],
        "memory_used_pct": 100.0 * memo["memory_used"],
        "lookups": memo["lookups"], "hits": memo["hits"], "misses": memo["misses"],
        "lower_bound": memo["entries"], "physical_moves": memo["physical_moves"],
        "sync_moves": memo["sync_moves"], "moves_over_lower_bound": moves / memo["entries"],
        "speedup_at_lower_bound": (memo["estimated_time_without_memo_s"]
                                   / (memo["entries"] * args.move_s + memo["compute_s"])),
        "robot_time_s": memo["robot_time_s"], "compute_s": memo["compute_s"],
        "disagreements": memo.get("disagreements", 0), "wall_s": round(wall, 1),
    }


def summarise(records: list[dict[str, Any]], label: str) -> dict[str, Any]:
    keys = (*COLUMNS, *EXTRA, "speedup_at_lower_bound")
    out: dict[str, Any] = {"env": label, "runs": len(records),
                           "solved": sum(r["solved"] for r in records)}
    for key in keys:
        values = [float(r[key]) for r in records]
        out[key] = statistics.fmean(values)
        out[f"{key}_sd"] = statistics.stdev(values) if len(values) > 1 else 0.0
    return out


def targets_met(average: dict[str, Any]) -> dict[str, bool]:
    return {"speedup": average["speedup"] >= TARGETS["speedup"],
            "moves_over_lower_bound": (average["moves_over_lower_bound"]
                                       <= TARGETS["moves_over_lower_bound"]),
            "memory_used_pct": average["memory_used_pct"] <= TARGETS["memory_used_pct"]}


def _command(records: list[dict[str, Any]]) -> str:
    seeds = sorted({r["seed"] for r in records})
    envs = sorted({r["env"] for r in records})
    line = (f"python benchmarks/table4.py --memo-entry {records[0]['memo_entry']} "
            f"--workers {records[0]['workers']} --seeds {len(seeds)} --first-seed {seeds[0]}")
    return line if envs == list("ABCDE") else f"{line} --envs {' '.join(envs)}"


def _rows(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    envs = sorted({r["env"] for r in records})
    return [*(summarise([r for r in records if r["env"] == env], env) for env in envs),
            summarise(records, "avg")]


def markdown(by_entry: dict[str, list[dict[str, Any]]], headline: str, move_s: float) -> str:
    """The section: Table 4 beside the paper's for ``headline``, then the moves against the
    lower bound for every memo entry measured."""
    records = by_entry[headline]
    rows = _rows(records)
    lines = [
        HEADING, "",
        f"Measured with `{_command(records)}`: every run is `evofleet up --task reaching "
        f"--env ENV --online --seed S --memo-entry {headline}` ({records[0]['workers']} "
        f"workers, population {records[0].get('population', 200)} and the rest of Table 3, "
        f"{records[0].get('move_s', move_s):g} s of robot time a "
        "physical or sync move, the run ending when solved or after 10 generation-equivalents "
        "without progress); the figures are the memo store's own statistics (the summary's "
        "`memo` object), means over the seeds, the standard deviation after ±. *Paper* is "
        "seed 000, Table 4 (one run each on the real arm). Actual time = robot time + compute "
        "time; estimated = every look-up a physical move; speed-up = estimated / actual; "
        "recall = hits / look-ups; memory used = entries / 216,000.", "",
        "| env | actual h (paper / ours) | estimated h | speed-up | recall % | memory used % "
        "| solved |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        paper = PAPER[row["env"] if row["env"] in PAPER else "avg"]
        cells = [f"{p:.2f} / {row[k]:.2f} ± {row[k + '_sd']:.2f}"
                 for p, k in zip(paper, COLUMNS, strict=True)]
        lines.append(f"| {row['env']} | {' | '.join(cells)} | {row['solved']}/{row['runs']} |")
    lines += [
        "", "Robot moves against the lower bound, one physical observation per distinct "
        "configuration the run needed: the space's `entries`, since a configuration enters a "
        "run's empty store only by being observed when a program needs it and the memo does "
        "not know it (sync moves pass known configurations only). *Speed-up at the bound* is "
        "what the run's look-ups would give with exactly that many moves. Memo entry `step`: "
        "a miss's physical move is one servo step of one joint from a known-free neighbour; "
        "`line`: a straight move from wherever the robot sees the configuration along "
        "known-free ones (`workers.MEMO_ENTRIES`).", "",
        "| env | memo entry | evaluations | lower bound | physical moves | sync moves | "
        "(physical + sync) / bound | speed-up | speed-up at the bound |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for entry, entry_records in by_entry.items():
        for row in _rows(entry_records):
            lines.append(
                f"| {row['env']} | {entry} | {row['evaluations']:.0f} | "
                f"{row['lower_bound']:.0f} | {row['physical_moves']:.0f} | "
                f"{row['sync_moves']:.0f} | {row['moves_over_lower_bound']:.3f} ± "
                f"{row['moves_over_lower_bound_sd']:.3f} | {row['speedup']:.1f} | "
                f"{row['speedup_at_lower_bound']:.1f} |")
    if len(by_entry) > 1:
        lines += ["", "Measured with " + ", ".join(f"`{_command(rs)}`"
                                                   for rs in by_entry.values()) + "."]
    lines += ["", _targets_text(rows[-1], headline)]
    return "\n".join(lines) + "\n"


def _targets_text(average: dict[str, Any], entry: str) -> str:
    met = targets_met(average)
    verdict = {True: "met", False: "not met"}
    return (
        f"Targets (memo entry `{entry}`, averages over A-E): speed-up at least "
        f"{TARGETS['speedup']:g}x: {average['speedup']:.1f}x, {verdict[met['speedup']]}; "
        f"robot moves within {TARGETS['moves_over_lower_bound']:g}x of the lower bound: "
        f"{average['moves_over_lower_bound']:.3f}, "
        f"{verdict[met['moves_over_lower_bound']]}; memory used at most "
        f"{TARGETS['memory_used_pct']:g} %: {average['memory_used_pct']:.2f} %, "
        f"{verdict[met['memory_used_pct']]}. No memo can beat the lower bound, so a run's "
        "speed-up is at most its *speed-up at the bound* (look-ups over distinct "
        "configurations needed), and its memory used is the bound over the capacity: both are "
        "set by how many distinct configurations the GP's programs visit before the run ends "
        "(a run solved in its first generation, as in A, has few look-ups per configuration), "
        "not by how the memo stores or reaches them. What the memo decides is the gap "
        "between the moves and the bound: the sync moves.")


def write_section(text: str, path: Path = RESULTS, heading: str = HEADING) -> None:
    """Replace (or append) the section under ``heading`` of ``path`` with ``text``, leaving
    every other section as it is."""
    old = path.read_text() if path.exists() else "# Results\n"
    start = old.find(heading + "\n")
    if start < 0:
        path.write_text(old.rstrip("\n") + "\n\n" + text)
        return
    end = old.find("\n## ", start + len(heading))
    rest = old[end + 1:] if end >= 0 else ""
    path.write_text(old[:start] + text + ("\n" + rest if rest else ""))


def run_all(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Every (environment, seed) run, ``jobs`` fleets at a time, printed as they end."""
    runs = [(env, seed) for env in args.envs
            for seed in range(args.first_seed, args.first_seed + args.seeds)]
    records: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="table4-") as tmp, \
            ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_one, env, seed, args, Path(tmp)) for env, seed in runs]
        for future in futures:
            record = future.result()
            records.append(record)
            print(json.dumps({"kind": "run", **record}), flush=True)
    return records


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="+", default=list("ABCDE"), help="default A..E")
    parser.add_argument("--seeds", type=int, default=5, help="runs per environment (default 5)")
    parser.add_argument("--first-seed", type=int, default=1, help="seed of the first run")
    parser.add_argument("--jobs", type=int, default=2, help="fleets run at a time (default 2)")
    parser.add_argument("--workers", type=int, default=2, help="workers per fleet (default 2)")
    parser.add_argument("--memo-entry", choices=["step", "line"], default="line",
                        help="how a miss enters the unknown configuration (default line)")
    parser.add_argument("--population", type=int, help="population (default: Table 3's 200)")
    parser.add_argument("--move-s", type=float, default=1.0,
                        help="robot time of a physical or sync move, s (default 1)")
    parser.add_argument("--timeout", type=float, default=1800.0, help="per run, s")
    parser.add_argument("--write-docs", action="store_true",
                        help=f"write the table into {RESULTS.relative_to(ROOT)}")
    parser.add_argument("--from", dest="saved", type=Path, nargs="+", metavar="JSONL",
                        help="no runs: tabulate the run lines previous invocations printed")
    args = parser.parse_args(argv)
    if args.saved:
        records = [r for path in args.saved for r in map(json.loads,
                                                        path.read_text().splitlines())
                   if r.get("kind") == "run"]
    else:
        records = run_all(args)
    by_entry: dict[str, list[dict[str, Any]]] = {}
    for record in records:
        by_entry.setdefault(record["memo_entry"], []).append(record)
    for entry, entry_records in by_entry.items():
        rows = _rows(entry_records)
        # the paper averages the environments' figures: so does "avg" (equal seeds per env)
        for row in rows:
            print(json.dumps({"kind": "summary", "memo_entry": entry, **row}), flush=True)
        print(json.dumps({"kind": "targets", "memo_entry": entry, "targets": TARGETS,
                          "met": targets_met(rows[-1])}), flush=True)
    if args.write_docs:
        headline = args.memo_entry if args.memo_entry in by_entry else next(iter(by_entry))
        write_section(markdown(by_entry, headline, args.move_s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
