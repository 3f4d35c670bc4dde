"""The grid cache: a grid classified once is loaded after, and a bad file is classified again."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import robot_agents._gridcache as gridcache
from robot_agents import (
    CACHE_ENV,
    LINK_RADIUS,
    ArmGeometry,
    Rect,
    cache_dir,
    cached_grid,
    classify_grid,
    load_cached_grid,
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

    monkeypatch.setattr(gridcache, "classify_grid", counting)
    return seen


def _files(cache: Path) -> list[Path]:
    return sorted(cache.glob("grid-*.npy"))


def test_a_grid_is_classified_once_then_loaded_equal(cache: Path,
                                                     classifications: list[str]) -> None:
    world = load_world("B")
    first = cached_grid(world, LINK_RADIUS)
    second = cached_grid(world, LINK_RADIUS)
    assert classifications == ["B"]
    assert len(_files(cache)) == 1
    assert np.array_equal(first.hit, second.hit) and np.array_equal(first.see, second.see)
    fresh = classify_grid(world, LINK_RADIUS)
    assert np.array_equal(second.hit, fresh.hit) and np.array_equal(second.see, fresh.see)


def test_a_geometry_takes_a_cached_grid_at_its_first_new_observation(
        cache: Path, classifications: list[str]) -> None:
    world = load_world("D")
    cached_grid(world, LINK_RADIUS)
    geometry = ArmGeometry(world)
    geometry.observe(world.start)
    assert geometry.has_grid and classifications == ["D"]
    reference = ArmGeometry(world, use_grid=False)
    assert geometry.observe((12, 40, 7)) == reference.observe((12, 40, 7))


def test_only_the_geometry_chooses_the_file(cache: Path, classifications: list[str]) -> None:
    world = load_world("C")
    cached_grid(world, LINK_RADIUS)
    cached_grid(replace(world, name="renamed", start=(1, 2, 3), steps=7), LINK_RADIUS)
    assert classifications == ["C"]
    moved = replace(world, obstacles=(*world.obstacles, Rect(10.0, 10.0, 20.0, 20.0)))
    cached_grid(moved, LINK_RADIUS)
    assert classifications == ["C", "C"] and len(_files(cache)) == 2


@pytest.mark.parametrize("damage", ["truncated", "wrong shape", "codes out of range"])
def test_a_damaged_file_is_classified_again_and_replaced(
        cache: Path, classifications: list[str], damage: str) -> None:
    world = load_world("E")
    good = cached_grid(world, LINK_RADIUS)
    (path,) = _files(cache)
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:1000])
    elif damage == "wrong shape":
        np.save(path, np.zeros((3, 10), np.int8))
    else:
        np.save(path, np.full((2, good.hit.size), 7, np.int8))
    assert load_cached_grid(world, LINK_RADIUS) is None
    again = cached_grid(world, LINK_RADIUS)
    assert classifications == ["E", "E"]
    assert np.array_equal(again.hit, good.hit) and np.array_equal(again.see, good.see)
    assert load_cached_grid(world, LINK_RADIUS) is not None


def test_an_empty_setting_turns_the_cache_off(monkeypatch: pytest.MonkeyPatch,
                                              classifications: list[str]) -> None:
    monkeypatch.setenv(CACHE_ENV, "")
    assert cache_dir() is None
    world = load_world("A")
    cached_grid(world, LINK_RADIUS)
    cached_grid(world, LINK_RADIUS)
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
    grid = cached_grid(world, LINK_RADIUS)
    assert np.array_equal(grid.hit, classify_grid(world, LINK_RADIUS).hit)
    assert list(tmp_path.iterdir()) == [blocker]
