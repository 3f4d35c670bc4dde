"""The collision grid of :class:`robot_agents.ArmGeometry`: build time, coverage, speed-up.

Per environment: the time to classify all ``60**3`` configurations with numpy (least of a few
builds), the time to read them back from the grid cache (a cache in a temporary directory),
the fraction the classification leaves undecided (those go to pymunk), and the
microseconds one new observation costs on the pure pymunk path (``use_grid=False``) and with
the grid built, over the same fixed-seed sample of distinct configurations, each on a fresh
geometry. Times are CPU time of this process (``time.process_time``).

``--full`` also checks every configuration's decided codes against pymunk (``hits`` and
``sees`` of its marks): about 20 s per environment, so not the default.

    python benchmarks/geometry.py --json
    python benchmarks/geometry.py --envs E --full --json
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import emit, load_env, machine, rounded

from robot_agents import (
    CACHE_ENV,
    LINK_RADIUS,
    POSITIONS_PER_JOINT,
    ArmGeometry,
    CollisionGrid,
    World,
    classify_grid,
    grid_codes,
    index_config,
    load_cached_codes,
)

SIZE = POSITIONS_PER_JOINT ** 3


def build_ms(world: World, repeats: int) -> float:
    """Least CPU time of ``repeats`` classifications of the grid, ms."""
    best = float("inf")
    for _ in range(repeats):
        started = time.process_time()
        classify_grid(world, LINK_RADIUS)
        best = min(best, time.process_time() - started)
    return 1e3 * best


def us_per_observation(world: World, sample: list[tuple[int, int, int]], use_grid: bool) -> float:
    """CPU time of one new observation over ``sample`` on a fresh geometry, us."""
    geometry = ArmGeometry(world, use_grid=use_grid)
    if use_grid:
        geometry.collision_grid()  # built before the clock starts: its cost is reported apart
    started = time.process_time()
    for config in sample:
        geometry.observe(config)
    return 1e6 * (time.process_time() - started) / len(sample)


def full_check(world: World, grid: CollisionGrid) -> dict[str, int]:
    """Every configuration's decided codes against pymunk: counts of agreement and of not."""
    geometry = ArmGeometry(world, use_grid=False)
    agree = disagree = 0
    for index in range(SIZE):
        marks = geometry.points(index_config(index))
        for code, exact in ((grid.hit[index], geometry.hits(marks)),
                            (grid.see[index], geometry.sees(marks[-1]))):
            if code != CollisionGrid.UNDECIDED:
                if (code == CollisionGrid.YES) == exact:
                    agree += 1
                else:
                    disagree += 1
    return {"full_decided_agree": agree, "full_decided_disagree": disagree}


def cache_read_ms(world: World, repeats: int) -> float:
    """Least CPU time of ``repeats`` reads of the grid from a cache of its own, ms."""
    saved = os.environ.get(CACHE_ENV)
    with tempfile.TemporaryDirectory() as cache:
        os.environ[CACHE_ENV] = cache
        try:
            grid_codes(world, LINK_RADIUS)
            best = float("inf")
            for _ in range(repeats):
                started = time.process_time()
                assert load_cached_codes(world, LINK_RADIUS) is not None
                best = min(best, time.process_time() - started)
        finally:
            if saved is None:
                del os.environ[CACHE_ENV]
            else:
                os.environ[CACHE_ENV] = saved
    return 1e3 * best


def measure(world: World, observations: int, repeats: int, seed: int,
            full: bool) -> dict[str, Any]:
    grid = classify_grid(world, LINK_RADIUS)
    rng = np.random.default_rng(seed)
    sample = [index_config(int(i)) for i in rng.choice(SIZE, observations, replace=False)]
    before = min(us_per_observation(world, sample, False) for _ in range(repeats))
    after = min(us_per_observation(world, sample, True) for _ in range(repeats))
    built = build_ms(world, repeats)
    record: dict[str, Any] = {
        "benchmark": "geometry", "env": world.name, "obstacles": len(world.obstacles),
        "build_ms": built, "cache_read_ms": cache_read_ms(world, repeats),
        "undecided_fraction": len(grid.undecided()) / SIZE,
        "hit_undecided": int(np.count_nonzero(grid.hit == CollisionGrid.UNDECIDED)),
        "see_undecided": int(np.count_nonzero(grid.see == CollisionGrid.UNDECIDED)),
        "observations": observations,
        "us_per_observation_pymunk": before, "us_per_observation_grid": after,
        "speedup": before / after,
        "break_even_observations": 1e3 * built / max(before - after, 1e-9),
        "grid_bytes": grid.hit.nbytes + grid.see.nbytes,
    }
    if full:
        record.update(full_check(world, grid))
    return rounded({**record, **machine()})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line per result")
    parser.add_argument("--envs", nargs="+", default=list("ABCDE"),
                        help="environments: A..E or .world paths (default all five)")
    parser.add_argument("--observations", type=int, default=8000,
                        help="distinct configurations observed per timing (default 8000)")
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds (least is kept)")
    parser.add_argument("--seed", type=int, default=2026, help="seed of the sample")
    parser.add_argument("--full", action="store_true",
                        help="check all 216,000 configurations against pymunk (~20 s per env)")
    args = parser.parse_args(argv)
    for env in args.envs:
        emit(measure(load_env(env).world, args.observations, args.repeats, args.seed, args.full),
             args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
