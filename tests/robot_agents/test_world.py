"""The ``.world`` environment format: what a good file gives, and that every bad line is named."""

from __future__ import annotations

from pathlib import Path

import pytest

from robot_agents import (
    DEFAULT_LINKS,
    Rect,
    WorldFileError,
    find_world,
    load_world,
    parse_world,
)

GOOD = """\
# a comment line, then a blank one

format 1
image 200 150            # width height
base 100 140
links 50 40 30
target 120.5 60.25 4
start 10 20 59
steps 321
obstacle 10 20 30 40
obstacle 150 100 170.5 149
"""

MINIMAL = "format 1\nimage 320 240\nbase 160 228\ntarget 50 50 5\nstart 30 30 30\n"


def test_good_file_gives_every_value() -> None:
    world = parse_world(GOOD, name="good")
    assert world.name == "good"
    assert (world.width, world.height) == (200, 150)
    assert world.base == (100.0, 140.0)
    assert world.links == (50.0, 40.0, 30.0)
    assert world.target == (120.5, 60.25)
    assert world.target_radius == 4.0
    assert world.start == (10, 20, 59)
    assert world.steps == 321
    assert world.obstacles == (Rect(10, 20, 30, 40), Rect(150, 100, 170.5, 149))


def test_optional_directives_have_defaults() -> None:
    world = parse_world(MINIMAL)
    assert world.links == DEFAULT_LINKS
    assert world.steps == 200
    assert world.obstacles == ()


def test_file_and_text_agree(tmp_path: Path) -> None:
    path = tmp_path / "mine.world"
    path.write_text(GOOD)
    from_file = load_world(str(path))
    assert from_file == parse_world(GOOD, name="mine", path=str(path))
    assert find_world(str(path)) == path


@pytest.mark.parametrize("name", list("ABCDE"))
def test_shipped_environments_load_by_name(name: str) -> None:
    world = load_world(name)
    assert world.name == name
    assert find_world(name).name == f"{name}.world"


def test_unknown_environment_lists_the_shipped_ones() -> None:
    with pytest.raises(WorldFileError, match="no such environment") as caught:
        find_world("Z")
    assert all(name in caught.value.reason for name in "ABCDE")


def test_unreadable_file_is_a_world_error(tmp_path: Path) -> None:
    with pytest.raises(WorldFileError, match="cannot read"):
        load_world(str(tmp_path / "absent.world"))


def _error(text: str) -> WorldFileError:
    with pytest.raises(WorldFileError) as caught:
        parse_world(text, path="bad.world")
    return caught.value


def _line_of(text: str, directive: str, occurrence: int = 1) -> int:
    numbers = [n for n, line in enumerate(text.splitlines(), 1) if line.split()[:1] == [directive]]
    return numbers[occurrence - 1]


@pytest.mark.parametrize(("extra", "reason"), [
    ("colour 1 2 3", "unknown directive 'colour'"),
    ("obstacle 1 2 3", "'obstacle' takes 4 numbers, got 3"),
    ("steps 100 200", "'steps' takes 1 numbers, got 2"),
    ("obstacle 1 2 three 4", "expected numbers"),
    ("obstacle 1 2 nan 4", "finite"),
    ("target 10 10 5", "'target' given twice (first on line 4)"),
])
def test_bad_line_is_named(extra: str, reason: str) -> None:
    text = MINIMAL + "\n" + extra + "\n"
    error = _error(text)
    assert error.line == len(text.splitlines())
    assert reason in error.reason
    assert str(error).startswith(f"bad.world:{error.line}: ")


@pytest.mark.parametrize("directive", ["format", "image", "base", "target", "start"])
def test_missing_required_directive_is_named(directive: str) -> None:
    text = "".join(line + "\n" for line in MINIMAL.splitlines() if not line.startswith(directive))
    error = _error(text)
    assert error.line == 0
    assert f"missing required directive {directive!r}" in error.reason


@pytest.mark.parametrize(("directive", "bad", "reason"), [
    ("format", "format 2", "unsupported format 2"),
    ("image", "image 8 240", "image size"),
    ("image", "image 320.5 240", "image size"),
    ("start", "start 30 60 30", "start positions"),
    ("start", "start 30 -1 30", "start positions"),
    ("start", "start 30 2.5 30", "start positions"),
    ("steps", "steps 0", "steps must be"),
    ("links", "links 70 0 40", "link lengths must be positive"),
    ("target", "target 50 50 0", "target radius must be positive"),
    ("obstacle", "obstacle 30 10 20 40", "x0 < x1 and y0 < y1"),
    ("obstacle", "obstacle 10 40 30 40", "x0 < x1 and y0 < y1"),
])
def test_value_out_of_range_names_its_line(directive: str, bad: str, reason: str) -> None:
    lines = [line for line in MINIMAL.splitlines() if not line.startswith(directive)]
    lines.insert(2, bad)
    text = "\n".join(lines) + "\n"
    error = _error(text)
    assert error.line == _line_of(text, directive)
    assert reason in error.reason
