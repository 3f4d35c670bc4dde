"""Durable run state: atomic checkpoints plus a write-ahead log of accepted results.

A result is acknowledged only after its record is appended to ``results.wal`` and fsynced, so
an acknowledged evaluation is never lost; batches that wait on the disk together share one
fdatasync (group commit). Every few seconds the whole state is written to
``checkpoint.msgpack`` atomically (write a temporary file, fsync, rename, fsync the directory)
and the log is emptied. ``--resume`` loads the checkpoint and replays the log records whose job
ids the checkpoint has not completed, so nothing is lost and nothing counted twice.
"""

from __future__ import annotations

import os
import struct
import threading
from pathlib import Path
from typing import Any

import msgpack

from ._errors import CheckpointError

__all__ = ["ResultLog", "read_checkpoint", "write_atomic", "write_checkpoint"]

CHECKPOINT = "checkpoint.msgpack"
RESULT_LOG = "results.wal"
CHECKPOINT_FORMAT = 1
_LENGTH = struct.Struct("<I")


def write_atomic(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` so a crash leaves either the old or the new file."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def write_checkpoint(run_dir: Path, state: dict[str, Any]) -> None:
    payload = msgpack.packb({"format": CHECKPOINT_FORMAT, **state}, use_bin_type=True)
    write_atomic(run_dir / CHECKPOINT, payload)


def read_checkpoint(run_dir: Path) -> dict[str, Any]:
    path = run_dir / CHECKPOINT
    try:
        state = msgpack.unpackb(path.read_bytes(), raw=False, strict_map_key=False)
    except FileNotFoundError:
        raise CheckpointError(f"no checkpoint in {run_dir}: was a run started there? "
                              f"(expected {path})") from None
    except (ValueError, msgpack.ExtraData, msgpack.FormatError) as exc:
        raise CheckpointError(f"checkpoint {path} is corrupt: {exc}") from exc
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"checkpoint {path} has an unknown format; it was written by "
                              "another version of evofleet")
    return state


class ResultLog:
    """Append-only, length-prefixed msgpack records; an append returns once they are on disk.

    Appends that arrive while an ``fdatasync`` is under way wait for it and then share the
    next one (group commit): under load one sync covers the batches of many workers, and still
    no append returns before its own records are durable. :meth:`write` and :meth:`sync` are
    the two halves of :meth:`append`, for a caller that must not hold its own lock while the
    disk works.
    """

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / RESULT_LOG
        self._handle = open(self.path, "ab")  # noqa: SIM115 - held open for the run
        self._state = threading.Condition()
        self._written = 0
        """Tickets handed out: one per non-empty write."""
        self._synced = 0
        """Every ticket up to this one is on disk (or in a checkpoint)."""
        self._syncing = False

    def append(self, records: list[dict[str, Any]]) -> None:
        """Write ``records`` and return once they are on disk."""
        self.sync(self.write(records))

    def write(self, records: list[dict[str, Any]]) -> int:
        """Write ``records`` (not yet durable); returns the ticket to :meth:`sync` on."""
        if not records:
            return 0
        chunk = b"".join(_LENGTH.pack(len(body)) + body for body in
                         (msgpack.packb(r, use_bin_type=True) for r in records))
        with self._state:
            self._handle.write(chunk)
            self._handle.flush()
            self._written += 1
            return self._written

    def sync(self, ticket: int) -> None:
        """Return once the write of ``ticket`` is on disk: the first caller to find no sync
        under way syncs everything written so far, for itself and all who wait."""
        with self._state:
            while self._synced < ticket:
                if self._syncing:
                    self._state.wait()
                    continue
                self._syncing, covered, done = True, self._written, False
                self._state.release()
                try:
                    os.fdatasync(self._handle.fileno())
                    done = True
                finally:
                    self._state.acquire()
                    self._syncing = False
                    if done:
                        self._synced = max(self._synced, covered)
                    self._state.notify_all()

    def truncate(self) -> None:
        """Empty the log: call only after a checkpoint holding every record written."""
        with self._state:
            self._handle.truncate(0)
            self._handle.seek(0)
            os.fdatasync(self._handle.fileno())
            self._synced = self._written
            self._state.notify_all()

    def close(self) -> None:
        self._handle.close()

    @staticmethod
    def read(run_dir: Path) -> list[dict[str, Any]]:
        """All complete records; a torn last record (crash mid-append) is ignored."""
        path = run_dir / RESULT_LOG
        if not path.exists():
            return []
        data = path.read_bytes()
        records, offset = [], 0
        while offset + _LENGTH.size <= len(data):
            (size,) = _LENGTH.unpack_from(data, offset)
            body = data[offset + _LENGTH.size: offset + _LENGTH.size + size]
            if len(body) < size:
                break
            records.append(msgpack.unpackb(body, raw=False))
            offset += _LENGTH.size + size
        return records
