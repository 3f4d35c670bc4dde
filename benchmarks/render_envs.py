"""Draw the reaching environments and print their configuration-space properties as JSON.

    .venv/bin/python benchmarks/render_envs.py [--out docs/img] [A B C D E | path.world ...]

Each picture shows the obstacles (black), the target (white circle), the arm at its start
configuration (blue), the pose where the greedy policy stops (red) and the end of one shortest
free path to a solution (green) with the end-effector track along it. One JSON line per
environment goes to stdout.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from robot_agents import ArmGeometry, Config, World, analyse_cspace, greedy_rollout, load_world

SCALE = 2
"""Picture pixels per world pixel."""
BACKGROUND = (185, 185, 185)
START_COLOUR = (200, 90, 30)
GREEDY_COLOUR = (40, 40, 220)
SOLUTION_COLOUR = (40, 160, 40)


def _px(point: Sequence[float]) -> tuple[int, int]:
    return round(point[0] * SCALE), round(point[1] * SCALE)


def _draw_arm(image: np.ndarray, geometry: ArmGeometry, config: Config,
              colour: tuple[int, int, int], thickness: int) -> None:
    marks = geometry.points(config)
    for a, b in itertools.pairwise(marks):
        cv2.line(image, _px(a), _px(b), colour, thickness, cv2.LINE_AA)
    for mark in marks:
        cv2.circle(image, _px(mark), 2 * SCALE, (0, 0, 0), -1, cv2.LINE_AA)


def render(world: World, geometry: ArmGeometry, path: list[Config] | None,
           greedy_path: list[Config]) -> np.ndarray:
    """The picture of one environment, BGR, ``SCALE`` times the world's image size."""
    image = np.full((world.height * SCALE, world.width * SCALE, 3), BACKGROUND, np.uint8)
    for rect in world.obstacles:
        cv2.rectangle(image, _px((rect.x0, rect.y0)), _px((rect.x1, rect.y1)), (0, 0, 0), -1)
    if path:
        track = np.array([_px(geometry.points(c)[-1]) for c in path], np.int32)
        cv2.polylines(image, [track], False, SOLUTION_COLOUR, 1, cv2.LINE_AA)
        _draw_arm(image, geometry, path[-1], SOLUTION_COLOUR, 2 * SCALE)
    _draw_arm(image, geometry, greedy_path[-1], GREEDY_COLOUR, 2 * SCALE)
    _draw_arm(image, geometry, world.start, START_COLOUR, 2 * SCALE)
    centre, radius = _px(world.target), round(world.target_radius * SCALE)
    cv2.circle(image, centre, radius, (255, 255, 255), -1, cv2.LINE_AA)
    cv2.circle(image, centre, radius, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, world.name, (8, 26), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 2)
    return image


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("worlds", nargs="*", default=list("ABCDE"),
                        help="environment names or .world paths (default: A B C D E)")
    parser.add_argument("--out", type=Path, default=Path("docs/img"),
                        help="directory for env_<name>.png (default: docs/img)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.worlds:
        world = load_world(name)
        geometry = ArmGeometry(world)
        began = time.perf_counter()
        report, path = analyse_cspace(geometry)
        seconds = time.perf_counter() - began
        _, greedy_path = greedy_rollout(geometry, world.start, world.steps)
        picture = args.out / f"env_{world.name}.png"
        if not cv2.imwrite(str(picture), render(world, geometry, path, greedy_path)):
            raise SystemExit(f"could not write {picture}: check that the directory is writable")
        print(json.dumps({**asdict(report), "analysis_seconds": round(seconds, 3),
                          "picture": str(picture)}))


if __name__ == "__main__":
    main()
