"""The coordinator: population, evolution strategies, variation operators (and the service).

The run configuration, checkpoints and leases import at once; the strategy, its operators and
the service (numpy, zenoh, the worlds) on first use, so that a launcher can read its run file
and start its workers before it pays for them.
"""

from typing import TYPE_CHECKING, Any

from ._checkpoint import ResultLog, read_checkpoint, write_atomic, write_checkpoint
from ._config import REPLACEMENT_NAMES, GPConfig
from ._errors import CheckpointError, ConfigError, CoordinatorError, ReportError, StateError
from ._ledger import Lease, Ledger, Outcome
from ._runconfig import (
    TASKS,
    DispatchConfig,
    RunConfig,
    config_of_run_dir,
    default_run_id,
    load_run_config,
    with_gp,
)

__all__ = [
    "DUPLICATE_REDRAWS",
    "KOZA_INTERNAL_RATE",
    "REPLACEMENT_NAMES",
    "STOP_REASONS",
    "TASKS",
    "CheckpointError",
    "ConfigError",
    "CoordinatorError",
    "CoordinatorService",
    "DispatchConfig",
    "Draws",
    "GPConfig",
    "InverseTournament",
    "Lease",
    "Ledger",
    "Outcome",
    "ReplaceWorst",
    "Replacement",
    "ReportError",
    "Reproduction",
    "ResultLog",
    "RunConfig",
    "Selection",
    "StateError",
    "SteadyState",
    "Strategy",
    "SubtreeCrossover",
    "SubtreeMutation",
    "Tournament",
    "Variation",
    "choose_point",
    "config_of_run_dir",
    "default_run_id",
    "full",
    "grow",
    "initial_programs",
    "load_run_config",
    "ramped",
    "read_checkpoint",
    "replacement_for",
    "with_gp",
    "write_atomic",
    "write_checkpoint",
    "write_fitness_curve",
]

_LAZY = {
    "Draws": "._draws",
    "DUPLICATE_REDRAWS": "._init",
    "full": "._init",
    "grow": "._init",
    "initial_programs": "._init",
    "ramped": "._init",
    "InverseTournament": "._replacement",
    "Replacement": "._replacement",
    "ReplaceWorst": "._replacement",
    "replacement_for": "._replacement",
    "write_fitness_curve": "._report",
    "Selection": "._selection",
    "Tournament": "._selection",
    "CoordinatorService": "._service",
    "STOP_REASONS": "._strategy",
    "SteadyState": "._strategy",
    "Strategy": "._strategy",
    "KOZA_INTERNAL_RATE": "._variation",
    "Reproduction": "._variation",
    "SubtreeCrossover": "._variation",
    "SubtreeMutation": "._variation",
    "Variation": "._variation",
    "choose_point": "._variation",
}

if TYPE_CHECKING:
    from ._draws import Draws
    from ._init import DUPLICATE_REDRAWS, full, grow, initial_programs, ramped
    from ._replacement import InverseTournament, Replacement, ReplaceWorst, replacement_for
    from ._report import write_fitness_curve
    from ._selection import Selection, Tournament
    from ._service import CoordinatorService
    from ._strategy import STOP_REASONS, SteadyState, Strategy
    from ._variation import (
        KOZA_INTERNAL_RATE,
        Reproduction,
        SubtreeCrossover,
        SubtreeMutation,
        Variation,
        choose_point,
    )


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'coordinator' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value
