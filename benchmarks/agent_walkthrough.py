"""The README's emulator walkthrough, repeated per noise level: does the agent finish its run?

    nice -n 15 python benchmarks/agent_walkthrough.py --repeats 10 --noise 0,1,2 [--parallel 3]

Each repeat runs the README's "Try it with the emulator" commands as they are written (router,
memo store, coordinator of a 20-evaluation run, emulator, agent with ``--move-ms 100
--reset-ms 300``, memo stats; ``tests/integration/walkthrough.py``) in a fresh directory on a
free port, adding only the emulator's ``--noise LEVEL --seed REPEAT`` (another emulated arm each
repeat: its servo offsets, link lengths and light are drawn from the seed) and the agent's
``--json``. Prints one JSON object: per noise level the runs completed (agent exit 0, the run's
coordinator done, at least 20 evaluations), evaluations, the agent's failures and their
causes, the jobs it handed back (no known-free way) and its robot moves. ``--parallel N``
runs N walkthroughs at once (each its own port, directory and emulator): an agent spends most
of its time waiting for its arm, so they share the cores, as fleets on one machine would; the
load changes the durations, and the late replies the agents asked again.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from schemas import free_endpoint  # noqa: E402
from tests.integration.walkthrough import Walkthrough  # noqa: E402

MIN_EVALUATIONS = 20


def one_run(level: float, repeat: int, device: str, timeout_s: float) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="evofleet-walkthrough-") as workdir:
        outcome = Walkthrough(Path(workdir), free_endpoint(), device=device,
                              extra={"emulate": ["--noise", str(level), "--seed", str(repeat)],
                                     "agent": ["--json"]},
                              agent_timeout_s=timeout_s).run()
    agent = outcome.outputs.get("agent", "")
    summary = _last_json(agent)
    evaluations = outcome.evaluations or 0
    completed = (outcome.agent_status == 0 and outcome.coordinator_status == 0
                 and evaluations >= MIN_EVALUATIONS)
    cause = None
    if outcome.agent_status != 0:
        cause = (summary or {}).get("failed") or _tail(agent)
    return {"noise": level, "repeat": repeat, "completed": completed,
            "agent_status": outcome.agent_status, "evaluations": evaluations,
            "agent_evaluations": (summary or {}).get("evaluations"),
            "handed_back": len(re.findall(r"handed back, no known-free path", agent)),
            "replanned_home": len(re.findall(r"planning from there", agent)),
            "arm_moves": (summary or {}).get("arm_moves"),
            "physical_moves": (summary or {}).get("physical_moves"),
            "late_replies": (summary or {}).get("late_replies"),
            "agent_s": round(outcome.agent_s, 1),
            "exit_after_run_s": (round(outcome.after_run_s, 2)
                                 if outcome.after_run_s is not None else None),
            "failure": cause}


def _last_json(text: str) -> dict[str, Any] | None:
    for line in reversed(text.splitlines()):
        if line.startswith("{"):
            try:
                return dict(json.loads(line))
            except ValueError:
                return None
    return None


def _tail(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    return lines[-1][-300:] if lines else "(no output)"


def per_level(runs: list[dict[str, Any]]) -> dict[str, Any]:
    moves = [r["arm_moves"] for r in runs if r["arm_moves"] is not None]
    return {
        "runs": len(runs), "completed": sum(r["completed"] for r in runs),
        "evaluations": sum(r["evaluations"] for r in runs),
        "agent_failures": sum(r["agent_status"] != 0 for r in runs),
        "failure_causes": [r["failure"] for r in runs if r["failure"]],
        "jobs_handed_back": sum(r["handed_back"] for r in runs),
        "late_replies": sum(r["late_replies"] or 0 for r in runs),
        "arm_moves_mean": round(statistics.fmean(moves), 1) if moves else None,
        "agent_s_median": round(statistics.median(r["agent_s"] for r in runs), 1),
        "exit_after_run_s_max": max((r["exit_after_run_s"] for r in runs
                                     if r["exit_after_run_s"] is not None), default=None)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=10, help="runs per noise level")
    parser.add_argument("--noise", default="0,1,2", help="noise levels, comma separated")
    parser.add_argument("--device", default="ssc32", choices=("ssc32", "maestro"))
    parser.add_argument("--parallel", type=int, default=1,
                        help="walkthroughs run at once (default 1)")
    parser.add_argument("--timeout", type=float, default=900.0,
                        help="longest an agent may take for one run, s (default 900)")
    args = parser.parse_args()
    levels = [float(v) for v in args.noise.split(",") if v]
    started = time.monotonic()
    cases = [(level, repeat) for level in levels for repeat in range(args.repeats)]
    runs = []
    with concurrent.futures.ThreadPoolExecutor(max(1, args.parallel)) as pool:
        futures = [pool.submit(one_run, level, repeat, args.device, args.timeout)
                   for level, repeat in cases]
        for future in concurrent.futures.as_completed(futures):
            runs.append(future.result())
            print(json.dumps(runs[-1]), file=sys.stderr, flush=True)
    runs.sort(key=lambda r: (r["noise"], r["repeat"]))
    print(json.dumps({
        "benchmark": "agent_walkthrough", "device": args.device, "repeats": args.repeats,
        "parallel": args.parallel,
        "min_evaluations": MIN_EVALUATIONS, "wall_s": round(time.monotonic() - started, 1),
        "levels": {f"{level:g}": per_level([r for r in runs if r["noise"] == level])
                   for level in levels},
        "runs": runs}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
