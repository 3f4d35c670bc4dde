"""The `evofleet` entry point itself."""

from __future__ import annotations

import argparse
import os

import pytest

from evofleet.cli import _MODULE_OF, build_parser, main


def test_blas_runs_one_thread_unless_the_user_says_otherwise(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    with pytest.raises(SystemExit):
        main(["--version"])
    assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    with pytest.raises(SystemExit):
        main(["--version"])
    assert os.environ["OPENBLAS_NUM_THREADS"] == "4"


def _commands(parser: argparse.ArgumentParser) -> set[str]:
    (subparsers,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return set(subparsers.choices)


def test_every_command_is_found_in_the_module_that_registers_it() -> None:
    assert _commands(build_parser()) == set(_MODULE_OF)
    for command in _MODULE_OF:
        assert command in _commands(build_parser([command, "--help"]))


def test_a_command_line_builds_only_its_own_commands_and_an_unknown_one_builds_all() -> None:
    assert _commands(build_parser(["status", "--help"])) < set(_MODULE_OF)
    assert _commands(build_parser(["memo", "stats"])) == {"memo"}
    assert _commands(build_parser(["no-such-command"])) == set(_MODULE_OF)
    assert _commands(build_parser(["--version"])) == set(_MODULE_OF)
