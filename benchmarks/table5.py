"""Seed 000, Table 5: robustness of programs evolved off-line and on-line, per environment.

Robustness is the percentage of test runs on the emulated arm in which the best program of an
evolution brings the end effector within 2 px of the target. Off-line programs are evolved on
the ideal simulator over the kinematics calibrated from a few camera measurements (seed 001,
section 3.1), on-line programs on the emulated arm through the memo; see ``_robustness.py`` for
how. Prints one JSON line per case and per environment, a summary line, and writes the table
into docs/results.md under "## Table 5 — robustness" beside the paper's numbers (several
noise levels: under "## Table 5 — robustness as the noise grows").

    python benchmarks/table5.py                       # noise level 1, A-E, one arm each
    python benchmarks/table5.py --noise 0,0.5,1,2     # how robustness moves as noise grows
    python benchmarks/table5.py --seeds 3             # three arms per environment
    python benchmarks/table5.py --vision full         # frames through the OpenCV vision (slow)
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _robustness import (
    Settings,
    add_options,
    by_env,
    compare_vision,
    robustness,
    run_all,
    settings_from,
    write_section,
)

PAPER = {"A": (82, 98), "B": (26, 76), "C": (82, 82), "D": (56, 60), "E": (28, 92)}
"""Seed 000, Table 5: robustness (%) of the off-line and the on-line program."""
PAPER_AVERAGE = (55, 82)
TARGET_POINTS = 20.0
"""The project aims at on-line robustness this many points above off-line, on average."""
HEADING = "Table 5 — robustness"
SWEEP_HEADING = "Table 5 — robustness as the noise grows"


def env_rows(records: list[dict[str, Any]], noise: float) -> list[dict[str, Any]]:
    rows = []
    for env, cases in by_env(records, noise).items():
        paper = PAPER.get(env, (None, None))
        rows.append({
            "table": 5, "env": env, "noise": noise, "arms": len(cases),
            "test_runs": sum(len(c["tests"]["online"]) for c in cases),
            "offline": robustness(cases, "offline"), "online": robustness(cases, "online"),
            "offline_when_solved": robustness(cases, "offline", solved_only=True),
            "online_when_solved": robustness(cases, "online", solved_only=True),
            "paper_offline": paper[0], "paper_online": paper[1],
            "offline_solved_in_sim": sum(c["offline"]["stop_reason"] == "solved" for c in cases),
            "online_solved_in_memo": sum(c["online"]["stop_reason"] == "solved" for c in cases),
            "offline_evaluations": [c["offline"]["evaluations"] for c in cases],
            "online_evaluations": [c["online"]["evaluations"] for c in cases],
            "online_physical_moves": [c["online"]["physical_moves"] for c in cases],
            "online_robot_time_h": [c["online"]["robot_time_h"] for c in cases],
            "online_wall_s": [c["online"]["wall_s"] for c in cases],
            "same_program": [c["online"]["program"] == c["offline"]["program"] for c in cases]})
    return rows


def averages(rows: list[dict[str, Any]], records: list[dict[str, Any]], noise: float
             ) -> dict[str, Any]:
    offline = statistics.fmean(r["offline"] for r in rows)
    online = statistics.fmean(r["online"] for r in rows)
    cases = [c for c in records if c["noise"] == noise]
    return {"table": 5, "summary": True, "noise": noise, "offline": offline, "online": online,
            "offline_when_solved": robustness(cases, "offline", solved_only=True),
            "online_when_solved": robustness(cases, "online", solved_only=True),
            "difference": online - offline, "target_points": TARGET_POINTS,
            "target_met": online - offline >= TARGET_POINTS,
            "paper_offline": PAPER_AVERAGE[0], "paper_online": PAPER_AVERAGE[1]}


def markdown(settings: Settings, rows: list[dict[str, Any]], summary: dict[str, Any],
             cases_s: float, command: str, checks: list[dict[str, Any]]) -> str:
    """The table at one noise level, beside the paper's."""
    lines = [
        f"Robustness (% of successful test runs) at noise level {summary['noise']:g}: "
        f"{settings.tests} test runs per best program and arm, {settings.seeds} emulated "
        f"arm(s) per environment, GP population {settings.population}, budgets "
        f"{settings.offline_evaluations} (off-line) and {settings.online_evaluations} (on-line) "
        "evaluations.",
        "",
        "| env | off-line | on-line | paper off-line | paper on-line | solved in sim / memo "
        "| solved only: off-line / on-line | evaluations off-line / on-line "
        "| on-line physical moves |",
        "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['env']} | {r['offline']:.0f} | {r['online']:.0f} | "
                     f"{r['paper_offline']} | {r['paper_online']} | "
                     f"{r['offline_solved_in_sim']}/{r['arms']} / "
                     f"{r['online_solved_in_memo']}/{r['arms']} | "
                     f"{_pct(r['offline_when_solved'])} / {_pct(r['online_when_solved'])} | "
                     f"{_joined(r['offline_evaluations'])} / "
                     f"{_joined(r['online_evaluations'])} | "
                     f"{_joined(r['online_physical_moves'])} |")
    lines.append(f"| **average** | **{summary['offline']:.0f}** | **{summary['online']:.0f}** | "
                 f"{PAPER_AVERAGE[0]} | {PAPER_AVERAGE[1]} | | "
                 f"{_pct(summary['offline_when_solved'])} / "
                 f"{_pct(summary['online_when_solved'])} | | |")
    lines += ["", f"On-line minus off-line: {summary['difference']:+.0f} points (the paper: "
              f"{PAPER_AVERAGE[1] - PAPER_AVERAGE[0]:+d}; the project's target: at least "
              f"+{TARGET_POINTS:.0f}, {'met' if summary['target_met'] else 'not met'}). "
              "An evolution that stops unsolved (10 generation-equivalents without progress, "
              "Table 3, or the budget) leaves a program that rarely reaches the target; the "
              "*solved only* columns count the test runs of the programs whose evolution "
              "reached fitness 1000 (in the simulator, or on the arm through the memo), pooled "
              "over the arms (– when none did).",
              "", _how(settings)]
    if checks:
        worst = max(c["max_mark_difference_px"] for c in checks)
        mean = statistics.fmean(c["mean_max_mark_difference_px"] for c in checks)
        agree = statistics.fmean(c["hit_agreement"] for c in checks)
        lines += ["", f"The measured marks against the OpenCV vision on rendered frames of the "
                  f"same arm ({sum(c['configs'] for c in checks)} configurations over "
                  f"{', '.join(c['env'] for c in checks)}): the farthest of the four marks "
                  f"{mean:.2f} px apart on average, {worst:.2f} px at most (each side with its "
                  f"own 0.3 px centroid noise); hit flags agree in {100 * agree:.0f}%."]
    lines += ["", _produced(command, cases_s)]
    return "\n".join(lines)


def sweep_markdown(settings: Settings,
                   tables: dict[float, tuple[list[dict[str, Any]], dict[str, Any]]],
                   cases_s: float, command: str) -> str:
    """Robustness per environment and on average at each noise level."""
    envs = [r["env"] for r in next(iter(tables.values()))[0]]
    lines = [f"Robustness (%, off-line / on-line) as the noise grows: level 0 is the ideal arm, "
             f"1 the NoiseModel magnitudes. {settings.tests} test runs per program and arm, "
             f"{settings.seeds} arm(s) per environment, budgets {settings.offline_evaluations} "
             f"(off-line) and {settings.online_evaluations} (on-line) evaluations.", "",
             "| noise level | " + " | ".join(envs) + " | average | on-line minus off-line "
             "| solved only |",
             "|---|" + "---|" * (len(envs) + 3)]
    for noise in sorted(tables):
        rows, summary = tables[noise]
        cells = [f"{r['offline']:.0f} / {r['online']:.0f}" for r in rows]
        lines.append(f"| {noise:g} | " + " | ".join(cells) + f" | {summary['offline']:.0f} / "
                     f"{summary['online']:.0f} | {summary['difference']:+.0f} | "
                     f"{_pct(summary['offline_when_solved'])} / "
                     f"{_pct(summary['online_when_solved'])} |")
    lines += ["", _produced(command, cases_s)]
    return "\n".join(lines)


def _pct(value: float) -> str:
    return "–" if math.isnan(value) else f"{value:.0f}"


def _joined(values: list[Any]) -> str:
    return ", ".join(map(str, values))


def _produced(command: str, cases_s: float) -> str:
    return (f"Produced by `{command}` (cases shared with the other table are taken from the "
            f"cache); the cases took {cases_s / 60:.1f} min of process time in all, in "
            "parallel processes on the shared 2-core machine.")


def _how(settings: Settings) -> str:
    vision = ("observations are the rig's true marks with the centroid noise, imaged through "
              "its lens and undistorted with the camera calibration (no frames rendered)"
              if settings.vision == "model" else
              "every observation comes from a rendered frame through the OpenCV vision")
    return ("How: the emulated arm (`robot_agents.EmulatedRig`: servo offsets, jitter and "
            "backlash, link lengths off nominal, lens distortion, noisy marks, uneven light, "
            "`NoiseModel().scaled(level)`) runs in-process on a virtual clock behind the "
            "physical arm's code path; " + vision + ". The off-line model is the ideal "
            "simulator with the shoulder position and link lengths fitted to "
            f"{settings.calibration_configs} camera measurements of the arm (seed 001, 3.1); "
            "the joints' zero offsets are not calibrated, as in the paper. The on-line "
            "evolution runs through `workers.MemoSource` with a real memo store over zenoh on "
            "loopback; the GP (`coordinator.SteadyState`, Table 3) runs in-process. Both "
            "evolutions of one arm start from the same seed. Each test run has its own noise "
            "seed, every move physical.")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_options(parser)
    parser.add_argument("--check-vision", type=int, default=0, metavar="N",
                        help="also compare the measured marks with the OpenCV vision on "
                        "rendered frames at N configurations per environment")
    args = parser.parse_args(argv)
    settings = settings_from(args)
    started = time.perf_counter()

    def progress(record: dict[str, Any], cached: bool) -> None:
        print(json.dumps({"case": True, "cached": cached, **record}), flush=True)

    records = run_all(settings, jobs=args.jobs, fresh=args.fresh, progress=progress)
    checks = [compare_vision(env, settings.noise[0], settings.first_seed, args.check_vision)
              for env in (settings.envs if args.check_vision else ())]
    for check in checks:
        print(json.dumps(check), flush=True)
    tables = {}
    for noise in settings.noise:
        rows = env_rows(records, noise)
        for row in rows:
            print(json.dumps(row), flush=True)
        tables[noise] = (rows, averages(rows, records, noise))
        print(json.dumps(tables[noise][1]), flush=True)
    wall = time.perf_counter() - started
    cases_s = sum(r["wall_s"] for r in records)
    print(json.dumps({"table": 5, "done": True, "wall_s": round(wall, 1),
                      "cases_process_s": round(cases_s, 1),
                      "mode": "emulated arm in-process on a virtual clock, GP in-process, "
                      f"memo store over zenoh on loopback, vision {settings.vision}"}))
    if not args.no_write:
        command = ("python benchmarks/table5.py " + " ".join(argv if argv is not None
                                                              else sys.argv[1:])).strip()
        if len(tables) == 1:
            rows, summary = next(iter(tables.values()))
            write_section(HEADING, markdown(settings, rows, summary, cases_s, command,
                                            checks))
        else:
            write_section(SWEEP_HEADING, sweep_markdown(settings, tables, cases_s, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())
