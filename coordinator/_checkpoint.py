"""Durable run state: atomic checkpoints plus a write-ahead log of accepted results.

A result is acknowledged only after its record is appended to ``results.wal`` and fsynced, so
an acknowledged evaluation is never lost. Every few seconds the whole state is written to
``checkpoint.msgpack`` atomically (write a temporary file, fsync, rename, fsync the directory)
and the log is emptied. ``--resume`` loads the checkpoint and replays the log records whose job
ids the checkpoint has not completed, so nothing is lost and nothing counted twice.
"""

from __future__ import annotations

import os
import struct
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
    """Append-only, length-prefixed msgpack records, fsynced per append."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / RESULT_LOG
        self._handle = open(self.path, "ab")  # noqa: SIM115 - held open for the run

    def append(self, records: list[dict[str, Any]]) -> None:
        if not records:
            return
        chunk = b"".join(_LENGTH.pack(len(body)) + body for body in
                         (msgpack.packb(r, use_bin_type=True) for r in records))
        self._handle.write(chunk)
        self._handle.flush()
        os.fdatasync(self._handle.fileno())

    def truncate(self) -> None:
        self._handle.truncate(0)
        self._handle.seek(0)
        os.fdatasync(self._handle.fileno())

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
