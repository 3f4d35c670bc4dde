"""The grid cache: a grid classified once is read after, and a bad file is classified again."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

import robot_agents._grid as grid_module
from robot_agents import (
    CACHE_ENV,
    LINK_RADIUS,
    ArmGeometry,
    Rect,
    cache_dir,
    classify_grid,
    grid_codes,
    load_cached_codes,
    load_world,
)


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture
def classifications(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The worlds classified from now on (by name)."""
    seen: list[str] = []

    def counting(world, radius):  # type: ignore[no-untyped-def]
        seen.append(world.name)
        return classify_grid(world, radius)

    monkeypatch.setattr(grid_module, "classify_grid", counting)
    return seen


def _files(cache: Path) -> list[Path]:
    return sorted(cache.glob("grid-*.bin"))


def test_a_grid_is_classified_once_then_loaded_equal(cache: Path,
                                                     classifications: list[str]) -> None:
    world = load_world("B")
    first = grid_codes(world, LINK_RADIUS)
    second = grid_codes(world, LINK_RADIUS)
    assert classifications == ["B"]
    assert len(_files(cache)) == 1
    fresh = classify_grid(world, LINK_RADIUS)
    assert first == second == (fresh.hit.tobytes(), fresh.see.tobytes())


def test_a_geometry_takes_a_cached_grid_at_its_first_new_observation(
        cache: Path, classifications: list[str]) -> None:
    world = load_world("D")
    grid_codes(world, LINK_RADIUS)
    geometry = ArmGeometry(world)
    geometry.observe(world.start)
    assert geometry.has_grid and classifications == ["D"]
    reference = ArmGeometry(world, use_grid=False)
    assert geometry.observe((12, 40, 7)) == reference.observe((12, 40, 7))


def test_only_the_geometry_chooses_the_file(cache: Path, classifications: list[str]) -> None:
    world = load_world("C")
    grid_codes(world, LINK_RADIUS)
    grid_codes(replace(world, name="renamed", start=(1, 2, 3), steps=7), LINK_RADIUS)
    assert classifications == ["C"]
    moved = replace(world, obstacles=(*world.obstacles, Rect(10.0, 10.0, 20.0, 20.0)))
    grid_codes(moved, LINK_RADIUS)
    assert classifications == ["C", "C"] and len(_files(cache)) == 2


@pytest.mark.parametrize("damage", ["truncated", "another version", "a code out of range"])
def test_a_damaged_file_is_classified_again_and_replaced(
        cache: Path, classifications: list[str], damage: str) -> None:
    world = load_world("E")
    good = grid_codes(world, LINK_RADIUS)
    (path,) = _files(cache)
    data = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(data[:1000])
    elif damage == "another version":
        path.write_bytes(data.replace(b"evofleet-grid 1 ", b"evofleet-grid 0 ", 1))
    else:
        path.write_bytes(data[:-1] + b"\x07")
    assert load_cached_codes(world, LINK_RADIUS) is None
    assert grid_codes(world, LINK_RADIUS) == good
    assert classifications == ["E", "E"]
    assert load_cached_codes(world, LINK_RADIUS) == good


def test_an_empty_setting_turns_the_cache_off(monkeypatch: pytest.MonkeyPatch,
                                              classifications: list[str]) -> None:
    monkeypatch.setenv(CACHE_ENV, "")
    assert cache_dir() is None
    world = load_world("A")
    grid_codes(world, LINK_RADIUS)
    grid_codes(world, LINK_RADIUS)
    assert classifications == ["A", "A"]


def test_the_default_is_the_users_cache_directory(monkeypatch: pytest.MonkeyPatch,
                                                  tmp_path: Path) -> None:
    monkeypatch.delenv(CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "evofleet"


def test_a_cache_that_cannot_be_written_costs_only_the_classification(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    monkeypatch.setenv(CACHE_ENV, str(blocker / "cache"))
    world = load_world("B")
    hit, _ = grid_codes(world, LINK_RADIUS)
    assert hit == classify_grid(world, LINK_RADIUS).hit.tobytes()
    assert list(tmp_path.iterdir()) == [blocker]


def test_a_simulated_worker_with_its_grid_in_the_cache_never_imports_numpy(
        cache: Path) -> None:
    world = load_world("B")
    grid_codes(world, LINK_RADIUS)
    script = (
        "import sys\n"
        "from robot_agents import load_world\n"
        "from workers import evaluate, GeometrySource\n"
        "from robot_agents import ArmGeometry\n"
        "from schemas import Program\n"
        "world = load_world('B')\n"
        "source = GeometrySource(ArmGeometry(world))\n"
        "program = Program.from_text('(IF-OR HitPT Sp (IF Farther Em Wm) Ep)')\n"
        "outcome = evaluate(program, source, world.start, world.steps)\n"
        "assert source.geometry.has_grid\n"
        "print(outcome.moves, 'numpy' in sys.modules, 'pymunk' in sys.modules)\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60, env={**os.environ, CACHE_ENV: str(cache)})
    assert done.returncode == 0, done.stderr
    moves, numpy_imported, pymunk_imported = done.stdout.split()
    assert int(moves) > 0
    assert (numpy_imported, pymunk_imported) == ("False", "False")
