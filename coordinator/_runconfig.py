"""The options of one experiment: what to evolve, where, with which seed and dispatch settings.

A run can be described by command-line options or by a TOML file (``--config FILE``)::

    task = "reaching"
    env = "B"            # shipped name A..E or a path to a .world file
    seed = 3
    [gp]                 # any GPConfig field
    population = 200
    [dispatch]           # any DispatchConfig field
    lease_s = 30.0
"""

from __future__ import annotations

import re
import time
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from ._config import GPConfig
from ._errors import ConfigError

__all__ = [
    "TASKS",
    "DispatchConfig",
    "RunConfig",
    "config_of_run_dir",
    "default_run_id",
    "load_run_config",
    "with_gp",
]

TASKS = ("reaching",)
"""Tasks the coordinator can run."""
RESERVED_RUN_IDS = frozenset({"memo", "agents"})
"""Key-expression chunks under the prefix that belong to the memo store and robot agents."""
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


@dataclass(frozen=True)
class DispatchConfig:
    """How jobs are leased and how often state is saved."""

    lease_s: float = 30.0
    """A lease ends this long after it was granted or last renewed, s."""
    grace_s: float = 3.0
    """A worker's liveliness token may be gone this long before its jobs are requeued, s."""
    max_batch: int = 32
    """Most jobs handed to one request, jobs."""
    checkpoint_s: float = 2.0
    """Interval between checkpoints, s."""
    linger_s: float = 1.0
    """After the run ends, keep answering at most this long, until every live worker has been
    told it is over, s."""
    retry_s: float = 0.05
    """Told to a worker that asks while nothing can be bred yet, s."""
    reuse_outcomes: bool | None = None
    """Evaluations are deterministic (simulated robots): a program evaluated before in this
    run is told its known fitness again instead of being sent out. It still counts as an
    evaluation, so the run goes as if it had been evaluated again. Leave it off where a
    robot's outcome varies between evaluations. None: as the launcher decides (on in a
    simulated ``evofleet up``, off otherwise)."""

    def __post_init__(self) -> None:
        for name in ("lease_s", "grace_s", "checkpoint_s", "linger_s", "retry_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0 <= value <= 86400:
                raise ConfigError(f"dispatch.{name} is {value!r}; give seconds in 0..86400")
        if not isinstance(self.max_batch, int) or not 1 <= self.max_batch <= 256:
            raise ConfigError(f"dispatch.max_batch is {self.max_batch!r}; give 1..256")
        if self.reuse_outcomes is not None and not isinstance(self.reuse_outcomes, bool):
            raise ConfigError(f"dispatch.reuse_outcomes is {self.reuse_outcomes!r}; give true "
                              "or false")


@dataclass(frozen=True)
class RunConfig:
    """One experiment."""

    run: str
    """Run id, used in key expressions and as the run directory's name."""
    task: str = "reaching"
    """Task name (one of TASKS)."""
    env: str = "A"
    """Environment: a shipped name (A..E) or a path to a .world file."""
    seed: int = 1
    """Seed of the run's random number generator."""
    gp: GPConfig = field(default_factory=GPConfig)
    """Evolution parameters."""
    dispatch: DispatchConfig = field(default_factory=DispatchConfig)
    """Lease and checkpoint parameters."""

    def __post_init__(self) -> None:
        if not _NAME.match(self.run):
            raise ConfigError(f"run id {self.run!r} must be 1..64 letters, digits, '-', '_' "
                              "or '.'")
        if self.run in RESERVED_RUN_IDS:
            raise ConfigError(f"run id {self.run!r} is reserved for the service's own keys; "
                              "choose another --run")
        if self.task not in TASKS:
            raise ConfigError(f"unknown task {self.task!r}; known: {', '.join(TASKS)}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"seed is {self.seed!r}; give a whole number >= 0")


def default_run_id(task: str, env: str, seed: int) -> str:
    stamp = time.strftime("%Y%m%dT%H%M%S")
    return f"{task}-{Path(env).stem}-s{seed}-{stamp}"


def _section(cls: type, values: Any, where: str) -> Any:
    if not isinstance(values, dict):
        raise ConfigError(f"{where} must be a table of settings")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown setting(s) {', '.join(unknown)} in {where}; "
                          f"known: {', '.join(sorted(known))}")
    return cls(**values)


def load_run_config(path: str | Path, **overrides: Any) -> RunConfig:
    """Read a TOML run file; keyword overrides (e.g. from the command line) win when not None."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read config {path}: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
    top = {k: v for k, v in data.items() if k not in ("gp", "dispatch")}
    unknown = sorted(set(top) - {"run", "task", "env", "seed"})
    if unknown:
        raise ConfigError(f"{path}: unknown setting(s) {', '.join(unknown)}; known: run, task, "
                          "env, seed, [gp], [dispatch]")
    top.update({k: v for k, v in overrides.items() if v is not None})
    gp = _section(GPConfig, data.get("gp", {}), f"{path} [gp]")
    dispatch = _section(DispatchConfig, data.get("dispatch", {}), f"{path} [dispatch]")
    task, env, seed = top.get("task", "reaching"), top.get("env", "A"), top.get("seed", 1)
    run = top.get("run") or default_run_id(str(task), str(env), int(seed))
    return RunConfig(run=run, task=task, env=env, seed=seed, gp=gp, dispatch=dispatch)


def with_gp(config: RunConfig, **changes: Any) -> RunConfig:
    """A copy with some GP fields changed (those given as None are left alone)."""
    changes = {k: v for k, v in changes.items() if v is not None}
    return replace(config, gp=replace(config.gp, **changes)) if changes else config


def config_of_run_dir(run_dir: str | Path) -> RunConfig:
    """The configuration a run was started with (its run.json), for ``--resume``."""
    import json

    path = Path(run_dir) / "run.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{run_dir} is not a run directory (no run.json); give the "
                          "directory a coordinator made under --runs-dir") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read {path}: {exc}") from exc
    gp = data.get("gp", {})
    return RunConfig(run=data["run"], task=data["task"], env=data["env"], seed=data["seed"],
                     gp=GPConfig(**gp), dispatch=DispatchConfig(**data.get("dispatch", {})))
