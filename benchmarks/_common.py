"""Helpers shared by the benchmark scripts: worlds, program sets, timing and JSON output.

Every script prints one JSON line per result with ``--json`` (and a readable line otherwise),
and records the machine it ran on, so that numbers from different runs can be told apart.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robot_agents import World, find_world, parse_world

__all__ = [
    "DOCS_IMG",
    "EnvFile",
    "Timing",
    "add_common_options",
    "emit",
    "load_env",
    "machine",
    "percentile",
    "program_texts",
    "rounded",
    "time_calls",
]

DOCS_IMG = Path(__file__).resolve().parent.parent / "docs" / "img"
"""Where the scripts save their plots."""


@dataclass(frozen=True)
class EnvFile:
    """A reaching world together with the text it was parsed from."""

    world: World
    """The parsed world."""
    text: str
    """The file's text (what a coordinator sends to its workers)."""
    path: str
    """Where it was read from."""


def load_env(name_or_path: str) -> EnvFile:
    """A shipped environment (``A``..``E``) or a ``.world`` file."""
    path = find_world(name_or_path)
    text = path.read_text()
    return EnvFile(parse_world(text, name=path.stem, path=str(path)), text, str(path))


def add_common_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="one JSON line per result")
    parser.add_argument("--env", default="A",
                        help="environment: A..E or a path to a .world file (default A)")


def program_texts(count: int, depth: int = 4, seed: int = 2026) -> list[str]:
    """``count`` distinct random programs (grow, root a function) in the seeds' text form."""
    from coordinator import initial_programs

    programs = initial_programs(count, depth, np.random.default_rng(seed))
    return [program.to_text() for program in programs]


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    return {"cpus": os.cpu_count(), "python": platform.python_version(),
            "implementation": platform.python_implementation(), "platform": sys.platform}


def emit(record: dict[str, Any], as_json: bool) -> None:
    """Print one result: a JSON line, or ``key=value`` pairs for a person."""
    if as_json:
        print(json.dumps(record), flush=True)
        return
    print("  ".join(f"{k}={_short(v)}" for k, v in record.items()), flush=True)


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def percentile(values: Sequence[float], fraction: float) -> float:
    """Nearest-rank percentile (``fraction`` in 0..1) of a non-empty sequence."""
    ordered = sorted(values)
    rank = max(1, math.ceil(fraction * len(ordered)))
    return ordered[rank - 1]


@dataclass(frozen=True)
class Timing:
    """Best and median of repeated timings of one workload."""

    best_s: float
    """Fastest repetition, s."""
    median_s: float
    """Median repetition, s."""
    repeats: int
    """Repetitions measured."""


def time_calls(work: Callable[[], object], repeats: int) -> Timing:
    """Run ``work`` ``repeats`` times and time each run with ``perf_counter``."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        work()
        times.append(time.perf_counter() - started)
    return Timing(min(times), statistics.median(times), repeats)


def rounded(record: dict[str, Any], digits: int = 4) -> dict[str, Any]:
    """Floats rounded to ``digits`` significant digits, for readable JSON."""
    return {k: (float(f"{v:.{digits}g}") if isinstance(v, float) else v)
            for k, v in record.items()}
