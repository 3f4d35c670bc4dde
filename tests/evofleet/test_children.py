"""The children of `evofleet up`: told their command line once, dismissed quietly."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from evofleet._children import Children, child_names


@pytest.fixture
def children() -> Iterator[Children]:
    made = Children()
    yield made
    made.stop()


def test_the_fleet_options_name_the_children() -> None:
    assert child_names(2, online=False) == ["worker-0", "worker-1"]
    assert child_names(1, online=True) == ["memo", "worker-0"]


def test_a_child_runs_the_command_line_it_is_told(children: Children) -> None:
    children.spawn("worker-0", ())
    children.spawn("worker-1", ())
    children.start("worker-0", ["--version"])
    children.start("worker-1", ["no-such-command"])
    assert children.processes["worker-0"].wait(30) == 0
    assert children.processes["worker-1"].wait(30) == 2  # the parser refused what it was told
    assert children.workers_failed()


def test_children_never_told_exit_quietly_when_dismissed(children: Children) -> None:
    children.spawn("worker-0", ())
    children.dismiss_idle()
    assert children.processes["worker-0"].wait(30) == 0
    assert not children.workers_failed()
