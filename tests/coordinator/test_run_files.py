"""The run files in examples/runs/ load, and table3.toml is what a run without a file gets."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import pytest

from coordinator import DispatchConfig, GPConfig, load_run_config

RUNS = Path(__file__).resolve().parents[2] / "examples" / "runs"


@pytest.mark.parametrize("path", sorted(RUNS.glob("*.toml")), ids=lambda p: p.name)
def test_every_example_run_file_loads(path: Path) -> None:
    config = load_run_config(path, run="example")
    assert config.task == "reaching" and config.run == "example"


def test_the_table3_file_spells_out_the_defaults() -> None:
    config = load_run_config(RUNS / "table3.toml", run="example")
    assert config.gp == GPConfig()
    named = {k: v for k, v in asdict(config.dispatch).items()
             if k in ("lease_s", "grace_s", "max_batch", "checkpoint_s")}
    assert named == {k: v for k, v in asdict(DispatchConfig()).items() if k in named}


def test_there_are_example_run_files() -> None:
    assert len(list(RUNS.glob("*.toml"))) >= 3
