"""Which robots may write to which memo space: the registry, kept in the store's database.

A robot id in an observation is chosen by whoever sends it. Three things bind it to a robot:
the router's access-control list lets each component send on its own observe key only
(``<prefix>/memo/<space>/observe/<robot>``), the store refuses an observation that names
another robot than its key, and a store started with ``--require-registration`` refuses a
robot that no operator registered for the space. Registrations are rows of the table
``robots`` in the store's SQLite database, each with who made it and when;
``evofleet memo register|unregister|robots --db PATH`` edits and lists them, also while the
store runs: the store reads the table at every observe request, so a change applies at once.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from dataclasses import dataclass

from schemas import is_name

from ._errors import RegistryError

__all__ = ["Registration", "RobotRegistry"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS robots (
    space TEXT NOT NULL, robot TEXT NOT NULL, registered_by TEXT NOT NULL,
    registered REAL NOT NULL, PRIMARY KEY (space, robot)) WITHOUT ROWID;
"""
_MAX_BY = 128
"""Longest provenance string kept, characters."""


@dataclass(frozen=True)
class Registration:
    """One robot allowed to write observations to one space."""

    space: str
    """Space name."""
    robot: str
    """Robot id, as its observations and its observe key name it."""
    by: str
    """Who registered it (an operator; ``user@host`` by default)."""
    time: float
    """When it was registered, s since the Unix epoch."""


class RobotRegistry:
    """The ``robots`` table of one memo database.

    It shares the storage's connection and lock (:attr:`MemoStorage.registry`), so a
    registration is as durable as an observation (WAL, ``synchronous=FULL``).
    """

    def __init__(self, db: sqlite3.Connection, lock: threading.Lock) -> None:
        self._db = db
        self._lock = lock
        with lock:
            db.executescript(_SCHEMA)

    def register(self, space: str, robot: str, by: str) -> tuple[Registration, bool]:
        """Allow ``robot`` to write to ``space``; the registration and whether it is new
        (registering a robot again keeps its first registration)."""
        _check_names(space, robot)
        if not by or len(by) > _MAX_BY or not by.isprintable():
            raise RegistryError(f"the registering operator must be named by 1..{_MAX_BY} "
                                "printable characters (--by)")
        with self._lock:
            cursor = self._db.execute("INSERT OR IGNORE INTO robots VALUES (?, ?, ?, ?)",
                                      (space, robot, by, time.time()))
            row = self._db.execute("SELECT * FROM robots WHERE space = ? AND robot = ?",
                                   (space, robot)).fetchone()
        return Registration(*row), cursor.rowcount == 1

    def unregister(self, space: str, robot: str) -> bool:
        """Withdraw ``robot``'s registration for ``space``; False if it had none. What it
        observed before stays in the memo."""
        _check_names(space, robot)
        with self._lock:
            cursor = self._db.execute("DELETE FROM robots WHERE space = ? AND robot = ?",
                                      (space, robot))
        return cursor.rowcount == 1

    def is_registered(self, space: str, robot: str) -> bool:
        with self._lock:
            return self._db.execute("SELECT 1 FROM robots WHERE space = ? AND robot = ?",
                                    (space, robot)).fetchone() is not None

    def robots(self, space: str = "") -> list[Registration]:
        """Every registration (of ``space`` only, if given), by space then robot."""
        where, args = ("WHERE space = ?", (space,)) if space else ("", ())
        with self._lock:
            rows = self._db.execute(f"SELECT * FROM robots {where} ORDER BY space, robot",
                                    args).fetchall()
        return [Registration(*row) for row in rows]


def _check_names(space: str, robot: str) -> None:
    for what, name in (("space", space), ("robot", robot)):
        if not is_name(name):
            raise RegistryError(f"{what} {name!r} is not a name: 1..64 ASCII letters, digits, "
                                "'-', '_' or '.'")
