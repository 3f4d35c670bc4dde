"""The result log's group commit: one fdatasync for the batches waiting together, and no append
returns before its own records are on disk, also when the process is killed."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import pytest

from coordinator import ResultLog


class SlowDisk:
    """os.fdatasync that takes a while and remembers how much of each file every sync covered.

    ``completed[path]`` lists the file sizes of the syncs that have finished: a record whose
    last byte lies within one of them is on disk.
    """

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.real = os.fdatasync
        self.calls = 0
        self.completed: list[int] = []
        self._lock = threading.Lock()

    def __call__(self, fd: int) -> None:
        covered = os.fstat(fd).st_size
        time.sleep(self.seconds)
        self.real(fd)
        with self._lock:
            self.calls += 1
            self.completed.append(covered)

    def durable_size(self) -> int:
        with self._lock:
            return max(self.completed, default=0)


def _record(job_id: str) -> dict[str, object]:
    return {"job_id": job_id, "program": ["Sp"], "fitness": 1.0, "worker": "w", "moves": 0}


def _record_ends(path: Path) -> dict[str, int]:
    """Job id -> offset one past its record, from the log's length-prefixed layout."""
    data, offset, ends = path.read_bytes(), 0, {}
    while offset < len(data):
        (size,) = struct.unpack_from("<I", data, offset)
        offset += 4 + size
        ends[msgpack.unpackb(data[offset - size:offset])["job_id"]] = offset
    return ends


def test_appends_waiting_together_share_one_sync_and_each_returns_durable(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    disk = SlowDisk(0.02)
    monkeypatch.setattr(os, "fdatasync", disk)
    log = ResultLog(tmp_path)
    durable_when_acked: dict[str, int] = {}

    def hand_in(worker: int) -> None:
        for batch in range(5):
            job_id = f"run.0.{worker}-{batch}"
            log.append([_record(job_id)])
            durable_when_acked[job_id] = disk.durable_size()

    threads = [threading.Thread(target=hand_in, args=(w,)) for w in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    log.close()

    assert len(durable_when_acked) == 40
    assert disk.calls < 40  # batches that waited together shared a sync
    assert {r["job_id"] for r in ResultLog.read(tmp_path)} == set(durable_when_acked)
    # Every append returned only after a sync that covered its record had finished.
    ends = _record_ends(log.path)
    for job_id, durable in durable_when_acked.items():
        assert durable >= ends[job_id], job_id


def test_a_failed_sync_fails_the_append_and_the_next_one_syncs_again(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    log = ResultLog(tmp_path)
    real = os.fdatasync

    def broken(fd: int) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(os, "fdatasync", broken)
    with pytest.raises(OSError):
        log.append([_record("run.0.1")])
    disk = SlowDisk(0.0)
    disk.real = real
    monkeypatch.setattr(os, "fdatasync", disk)
    log.append([_record("run.0.2")])
    assert disk.calls == 1  # the failed one was not taken as durable
    log.close()


def test_truncate_after_a_checkpoint_counts_as_durable(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    log = ResultLog(tmp_path)
    ticket = log.write([_record("run.0.1")])
    log.truncate()  # a checkpoint now holds the record
    disk = SlowDisk(0.0)
    monkeypatch.setattr(os, "fdatasync", disk)
    log.sync(ticket)
    assert disk.calls == 0
    assert ResultLog.read(tmp_path) == []
    log.append([])  # nothing to write, nothing to sync
    assert disk.calls == 0
    log.close()


WRITER = """
import sys, threading
from pathlib import Path
from coordinator import ResultLog

log = ResultLog(Path(sys.argv[1]))
lock = threading.Lock()

def hand_in(worker):
    for batch in range(10_000):
        job_id = f"run.0.{worker}-{batch}"
        log.append([{"job_id": job_id, "program": ["Sp"], "fitness": 1.0}])
        with lock:
            print(job_id, flush=True)  # the acknowledgement

for worker in range(4):
    threading.Thread(target=hand_in, args=(worker,), daemon=True).start()
threading.Event().wait()
"""


def test_every_acknowledged_record_is_in_the_log_after_a_kill(tmp_path: Path) -> None:
    process = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path)],
                               stdout=subprocess.PIPE, text=True)
    acked: list[str] = []
    try:
        assert process.stdout is not None
        while len(acked) < 200:
            line = process.stdout.readline()
            assert line, "the writer ended early"
            acked.append(line.strip())
    finally:
        process.kill()  # mid-append, with batches waiting on the disk
        process.wait(10)
    logged = {record["job_id"] for record in ResultLog.read(tmp_path)}
    assert set(acked) <= logged


def test_a_log_cut_at_any_byte_of_its_last_record_reads_as_the_records_before(
        tmp_path: Path) -> None:
    log = ResultLog(tmp_path)
    log.append([_record(f"run.0.{serial}") for serial in range(3)])
    log.append([{**_record("run.0.3"), "program": ["IF", "Sp", "Sp"] * 5}])
    log.close()
    data = log.path.read_bytes()
    last = _record_ends(log.path)["run.0.2"]  # where the last record begins
    whole = ResultLog.read(tmp_path)
    assert [r["job_id"] for r in whole] == [f"run.0.{serial}" for serial in range(4)]
    for cut in range(last, len(data)):  # in its length prefix, then in its body
        log.path.write_bytes(data[:cut])
        assert ResultLog.read(tmp_path) == whole[:3], cut
