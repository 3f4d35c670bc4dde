"""Errors of the coordinator.

Exception tree::

    CoordinatorError         anything the coordinator refuses
    ├── ConfigError          a GPConfig (or run option) that does not make sense; says the fix
    ├── StateError           a saved strategy state that cannot be resumed from
    ├── CheckpointError      a run directory's checkpoint that is missing, corrupt or foreign
    └── ReportError          a run output (the fitness curve image) that cannot be written
"""

from __future__ import annotations

__all__ = ["CheckpointError", "ConfigError", "CoordinatorError", "ReportError",
           "StateError"]


class CoordinatorError(Exception):
    """Base of every error the coordinator raises on purpose."""


class ConfigError(CoordinatorError, ValueError):
    """A configuration value out of range; the message names the field and the fix."""


class StateError(CoordinatorError, ValueError):
    """A strategy state (e.g. from a checkpoint) that is malformed or belongs to another run."""


class CheckpointError(CoordinatorError):
    """A checkpoint that cannot be read or written; the message names the file and the fix."""


class ReportError(CoordinatorError, OSError):
    """A run output that cannot be written; the message names the file and the fix."""
