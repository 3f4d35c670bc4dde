"""A client's journal: observations and counter reports not yet acknowledged by the store.

Each observation cost robot time, so none may be lost when the store or the worker dies. The
client appends an observation (and each sealed counter report) to the journal, fsynced, before
sending it, and appends an acknowledgement record when the store acknowledged it. A client
opened on the same journal later sends everything still unacknowledged again, under the same
observation ids, client id and report sequence numbers, and the store keeps each once.

Format: JSON lines. The first line is the header
``{"t": "header", "format": 1, "space": ..., "client": ..., "seq": <last report seq>}``;
then ``{"t": "obs", "obs": {...}}``, ``{"t": "ack", "ids": [...]}``,
``{"t": "report", "seq": n, "counters": {...}}``, ``{"t": "report_ack", "seq": n}``.
The file is rewritten (atomically) with only what is pending when it is opened, which also
drops a line torn by a crash, and whenever everything has been acknowledged.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import uuid
from pathlib import Path
from typing import IO, Any

from ._errors import JournalError

__all__ = ["Journal"]

FORMAT = 1
_COMPACT_BYTES = 256 * 1024
log = logging.getLogger("memo_store")


class Journal:
    """The journal file of one client in one space; locked against a second user."""

    def __init__(self, path: str | Path, space: str, fsync: bool = True) -> None:
        self.path = Path(path)
        self.space = space
        self.fsync = fsync
        self.client = f"c-{uuid.uuid4().hex[:16]}"
        """Client id, kept across restarts so that report sequence numbers stay unique."""
        self.seq = 0
        """Last report sequence number used."""
        self.observations: dict[str, dict[str, Any]] = {}
        """Unacknowledged observations by id, as wire maps, oldest first."""
        self.reports: dict[int, dict[str, Any]] = {}
        """Unacknowledged reports by sequence number, as wire maps."""
        self._lock = self._acquire_lock()
        try:
            if self.path.exists():
                self._read()
            self._rewrite()
            self._file: IO[str] = self.path.open("a", encoding="utf-8")
        except OSError as exc:
            self._release_lock()
            raise JournalError(f"cannot use the journal {self.path}: {exc.strerror}") from exc
        except JournalError:
            self._release_lock()
            raise

    def _acquire_lock(self) -> IO[str]:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            lock = open(self.path.with_name(self.path.name + ".lock"), "w")  # noqa: SIM115
        except OSError as exc:
            raise JournalError(f"cannot create the journal {self.path}: {exc.strerror}") from exc
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            raise JournalError(f"the journal {self.path} is in use by another memo client; "
                               "give each worker its own journal file") from None
        return lock

    def _release_lock(self) -> None:
        with contextlib.suppress(OSError):
            fcntl.flock(self._lock.fileno(), fcntl.LOCK_UN)
        self._lock.close()

    def _read(self) -> None:
        lines = self.path.read_text(encoding="utf-8").splitlines()
        for number, line in enumerate(lines, start=1):
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                if number == len(lines):
                    log.warning("%s: dropping the last line, torn by a crash", self.path)
                    continue
                raise JournalError(f"{self.path}:{number}: not a journal record; move the "
                                   "file away if it is not a memo journal") from None
            self._apply(record, number)

    def _apply(self, record: Any, number: int) -> None:
        kind = record.get("t") if isinstance(record, dict) else None
        if kind == "header":
            if record.get("space") != self.space:
                raise JournalError(f"{self.path} is the journal of space "
                                   f"{record.get('space')!r}, not {self.space!r}; use one "
                                   "journal per space")
            self.client = str(record["client"])
            self.seq = max(self.seq, int(record.get("seq", 0)))
        elif kind == "obs":
            self.observations[record["obs"]["obs_id"]] = record["obs"]
        elif kind == "ack":
            for obs_id in record["ids"]:
                self.observations.pop(obs_id, None)
        elif kind == "report":
            self.reports[int(record["seq"])] = record["counters"]
            self.seq = max(self.seq, int(record["seq"]))
        elif kind == "report_ack":
            self.reports.pop(int(record["seq"]), None)
        else:
            raise JournalError(f"{self.path}:{number}: unknown journal record {str(record)[:60]}")

    def _rewrite(self) -> None:
        """Replace the file by the header and what is pending (write, fsync, rename)."""
        tmp = self.path.with_name(self.path.name + ".tmp")
        with tmp.open("w", encoding="utf-8") as out:
            out.write(_line({"t": "header", "format": FORMAT, "space": self.space,
                             "client": self.client, "seq": self.seq}))
            for obs in self.observations.values():
                out.write(_line({"t": "obs", "obs": obs}))
            for seq, counters in sorted(self.reports.items()):
                out.write(_line({"t": "report", "seq": seq, "counters": counters}))
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, self.path)
        directory = os.open(self.path.parent, os.O_RDONLY)
        try:
            os.fsync(directory)
        finally:
            os.close(directory)

    def _append(self, record: dict[str, Any], durable: bool = True) -> None:
        try:
            self._file.write(_line(record))
            self._file.flush()
            if durable and self.fsync:
                os.fsync(self._file.fileno())
        except OSError as exc:
            raise JournalError(f"cannot write the journal {self.path}: {exc.strerror}") from exc

    def add_observation(self, obs: dict[str, Any]) -> None:
        """Record an observation before it is sent."""
        self.observations[obs["obs_id"]] = obs
        self._append({"t": "obs", "obs": obs})

    def ack_observations(self, ids: list[str]) -> None:
        """The store holds these observations now."""
        for obs_id in ids:
            self.observations.pop(obs_id, None)
        # losing an ack record only causes a resend that the store ignores: no fsync needed
        self._append({"t": "ack", "ids": ids}, durable=False)
        self._compact_if_clear()

    def add_report(self, counters: dict[str, Any]) -> int:
        """Seal a report under the next sequence number and record it; returns the number."""
        self.seq += 1
        self.reports[self.seq] = counters
        self._append({"t": "report", "seq": self.seq, "counters": counters})
        return self.seq

    def ack_report(self, seq: int) -> None:
        self.reports.pop(seq, None)
        self._append({"t": "report_ack", "seq": seq}, durable=False)
        self._compact_if_clear()

    def _compact_if_clear(self) -> None:
        if self.observations or self.reports or self._file.tell() < _COMPACT_BYTES:
            return
        self._file.close()
        self._rewrite()
        self._file = self.path.open("a", encoding="utf-8")

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._file.close()
        self._release_lock()


def _line(record: dict[str, Any]) -> str:
    return json.dumps(record, separators=(",", ":")) + "\n"
