"""The coordinator: population, evolution strategies, variation operators (and the service)."""

from ._checkpoint import ResultLog, read_checkpoint, write_atomic, write_checkpoint
from ._config import REPLACEMENT_NAMES, GPConfig
from ._draws import Draws
from ._errors import CheckpointError, ConfigError, CoordinatorError, ReportError, StateError
from ._init import DUPLICATE_REDRAWS, full, grow, initial_programs, ramped
from ._ledger import Lease, Ledger, Outcome
from ._replacement import InverseTournament, Replacement, ReplaceWorst, replacement_for
from ._report import write_fitness_curve
from ._runconfig import (
    TASKS,
    DispatchConfig,
    RunConfig,
    config_of_run_dir,
    default_run_id,
    load_run_config,
    with_gp,
)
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
