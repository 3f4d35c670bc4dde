"""Seed 000, Table 6: configurations not found in the memory, in successful and failed runs.

Each best program of an on-line evolution is run on the emulated arm (every move physical),
and each configuration it requests (the start and every move) is looked up in the memo that
evolution built, without using or changing it (``EvaluationMemo.misses`` of each test run).
Reported per environment: the average misses of the successful and of the failed test runs,
beside the paper's. The same for the off-line programs against the same memo goes into the JSON
lines. Shares its cases with ``table5.py`` (cached by settings); see ``_robustness.py``. Writes
the table into docs/results.md under "## Table 6 — configurations not in the memory".

    python benchmarks/table6.py
    python benchmarks/table6.py --noise 0,0.5,1,2 --seeds 3
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _robustness import (
    add_options,
    by_env,
    mean_or_none,
    run_all,
    settings_from,
    write_section,
)

PAPER = {"A": (15, 140), "B": (81, 112), "C": (63, 214), "D": (27, 83), "E": (33, 102)}
"""Seed 000, Table 6: average moves to configurations not in the memory, success / failure."""
PAPER_AVERAGE = (44, 130)
HEADING = "Table 6 — configurations not in the memory"
SWEEP_HEADING = "Table 6 — configurations not in the memory as the noise grows"


def split(cases: list[dict[str, Any]], kind: str) -> tuple[list[int], list[int]]:
    """Misses of the successful and of the failed test runs of the ``kind`` programs."""
    runs = [run for case in cases for run in case["tests"][kind]]
    return ([r["misses"] for r in runs if r["success"]],
            [r["misses"] for r in runs if not r["success"]])


def env_rows(records: list[dict[str, Any]], noise: float) -> list[dict[str, Any]]:
    rows = []
    for env, cases in by_env(records, noise).items():
        success, failure = split(cases, "online")
        off_success, off_failure = split(cases, "offline")
        paper = PAPER.get(env, (None, None))
        rows.append({"table": 6, "env": env, "noise": noise,
                     "success_runs": len(success), "failure_runs": len(failure),
                     "misses_success": mean_or_none(success),
                     "misses_failure": mean_or_none(failure),
                     "paper_success": paper[0], "paper_failure": paper[1],
                     "offline_success_runs": len(off_success),
                     "offline_failure_runs": len(off_failure),
                     "offline_misses_success": mean_or_none(off_success),
                     "offline_misses_failure": mean_or_none(off_failure),
                     "memo_entries": [c["online"]["entries"] for c in cases]})
    return rows


def summary(rows: list[dict[str, Any]], records: list[dict[str, Any]], noise: float
            ) -> dict[str, Any]:
    cases = [c for c in records if c["noise"] == noise]
    success, failure = split(cases, "online")
    off_success, off_failure = split(cases, "offline")
    per_env_s = [r["misses_success"] for r in rows if r["misses_success"] is not None]
    per_env_f = [r["misses_failure"] for r in rows if r["misses_failure"] is not None]
    return {"table": 6, "summary": True, "noise": noise,
            "average_success": mean_or_none(per_env_s),
            "average_failure": mean_or_none(per_env_f),
            "pooled_success": mean_or_none(success), "pooled_failure": mean_or_none(failure),
            "pooled_offline_success": mean_or_none(off_success),
            "pooled_offline_failure": mean_or_none(off_failure),
            "success_runs": len(success), "failure_runs": len(failure),
            "paper_success": PAPER_AVERAGE[0], "paper_failure": PAPER_AVERAGE[1]}


def _cell(value: float | None, runs: int) -> str:
    return "–" if value is None else f"{value:.1f} ({runs})"


def markdown(rows: list[dict[str, Any]], total: dict[str, Any], cases_s: float,
             command: str) -> str:
    """The table at one noise level, beside the paper's."""
    lines = [
        f"Average number of requested configurations not found in the memory built by the "
        f"on-line evolution, in the successful and in the failed test runs of its best program "
        f"(noise level {total['noise']:g}; the number of runs in brackets; – where there was no "
        "such run). Settings and runs as in Table 5.",
        "",
        "| env | success | failure | paper success | paper failure |",
        "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['env']} | {_cell(r['misses_success'], r['success_runs'])} | "
                     f"{_cell(r['misses_failure'], r['failure_runs'])} | "
                     f"{r['paper_success']} | {r['paper_failure']} |")
    lines.append(f"| **average** | **{_cell(total['average_success'], total['success_runs'])}**"
                 f" | **{_cell(total['average_failure'], total['failure_runs'])}** | "
                 f"{PAPER_AVERAGE[0]} | {PAPER_AVERAGE[1]} |")
    off_s, off_f = total["pooled_offline_success"], total["pooled_offline_failure"]
    lines += ["", "Averages over environments of the per-environment means. The off-line "
              "programs' test runs against the same memory: "
              f"{_fmt(off_s)} in successful, {_fmt(off_f)} in failed runs (pooled over the "
              "environments).", "", _produced(command, cases_s)]
    return "\n".join(lines)


def sweep_markdown(levels: dict[float, dict[str, Any]], cases_s: float, command: str) -> str:
    lines = ["Configurations not found in the memory as the noise grows (on-line programs, "
             "pooled over the environments; runs in brackets):", "",
             "| noise level | success | failure |", "|---|---|---|"]
    for level in sorted(levels):
        t = levels[level]
        lines.append(f"| {level:g} | {_cell(t['pooled_success'], t['success_runs'])} | "
                     f"{_cell(t['pooled_failure'], t['failure_runs'])} |")
    lines += ["", _produced(command, cases_s)]
    return "\n".join(lines)


def _produced(command: str, cases_s: float) -> str:
    return (f"Produced by `{command}` (cases shared with the other table are taken from the "
            f"cache); the cases took {cases_s / 60:.1f} min of process time in all, in "
            "parallel processes on the shared 2-core machine.")


def _fmt(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_options(parser)
    args = parser.parse_args(argv)
    settings = settings_from(args)
    started = time.perf_counter()

    def progress(record: dict[str, Any], cached: bool) -> None:
        print(json.dumps({"case": True, "cached": cached, "env": record["env"],
                          "noise": record["noise"], "seed": record["seed"],
                          "wall_s": record["wall_s"]}), flush=True)

    records = run_all(settings, jobs=args.jobs, fresh=args.fresh, progress=progress)
    levels: dict[float, dict[str, Any]] = {}
    tables = {}
    for noise in settings.noise:
        rows = env_rows(records, noise)
        for row in rows:
            print(json.dumps(row), flush=True)
        levels[noise] = summary(rows, records, noise)
        tables[noise] = rows
        print(json.dumps(levels[noise]), flush=True)
    wall = time.perf_counter() - started
    cases_s = sum(r["wall_s"] for r in records)
    main_level = 1.0 if 1.0 in tables else settings.noise[0]
    s, f = levels[main_level]["average_success"], levels[main_level]["average_failure"]
    ratio = f / s if s and f is not None else None
    print(json.dumps({"table": 6, "done": True, "wall_s": round(wall, 1),
                      "cases_process_s": round(cases_s, 1),
                      "failure_over_success": ratio, "paper_failure_over_success": 130 / 44,
                      "mode": "emulated arm in-process on a virtual clock, GP in-process, "
                      f"memo store over zenoh on loopback, vision {settings.vision}"}))
    if not args.no_write:
        command = ("python benchmarks/table6.py " + " ".join(argv if argv is not None
                                                              else sys.argv[1:])).strip()
        if len(tables) == 1:
            write_section(HEADING, markdown(tables[main_level], levels[main_level], cases_s,
                                            command))
        else:
            write_section(SWEEP_HEADING, sweep_markdown(levels, cases_s, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())
