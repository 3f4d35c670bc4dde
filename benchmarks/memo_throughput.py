"""Memo store throughput: batched look-ups over zenoh, local cache hits, durable writes, size.

    python benchmarks/memo_throughput.py --json [--entries 20000] [--batch 4096]

A store (MemoService on a SQLite file in WAL mode) and a client on a router on loopback, in one
process. Prints one JSON line per figure.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from memo_store import Lookup, MemoClient, MemoService, MemoStorage, SpaceSpec, request
from schemas import Keys, free_endpoint, open_session

SPEC = SpaceSpec(name="arm3.bench.ideal.sim", world="bench")


def _observations(client: MemoClient, keys: np.ndarray) -> list[Any]:
    points = [(160.0, 228.0), (160.0, 158.0), (160.0, 103.0), (160.0, 63.0)]
    return [client.new_observation(tuple(int(v) for v in key), points, False, True, 50.0,
                                   "bench", False) for key in keys]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--entries", type=int, default=20_000)
    parser.add_argument("--batch", type=int, default=4096, help="keys per look-up query")
    parser.add_argument("--json", action="store_true", help="JSON lines (the default)")
    args = parser.parse_args()
    rng = np.random.default_rng(1)
    flat = rng.choice(SPEC.capacity, size=args.entries, replace=False)
    keys = np.stack([flat // 3600, (flat // 60) % 60, flat % 60], axis=1)
    endpoint = free_endpoint()
    with tempfile.TemporaryDirectory() as tmp, open_session("router", listen=[endpoint]), \
            open_session("client", connect=[endpoint]) as server_session, \
            open_session("client", connect=[endpoint]) as session:
        db = Path(tmp) / "memo.sqlite"
        service = MemoService(server_session, MemoStorage(db)).start()
        try:
            rows = _measure(session, keys, args.batch, db)
        finally:
            service.close()
    for row in rows:
        print(json.dumps(row))
    return 0


def _measure(session: Any, keys: np.ndarray, batch: int, db: Path) -> list[dict[str, Any]]:
    rows = []
    with MemoClient(session, SPEC, preload=False, prefetch=False) as writer:
        observations = _observations(writer, keys)
        started = time.perf_counter()
        for i in range(0, len(observations), 1024):
            writer.record_many(observations[i:i + 1024])
        assert writer.flush()
        seconds = time.perf_counter() - started
        rows.append({"figure": "durable acknowledged writes", "per_s": round(len(keys) / seconds),
                     "observations": len(keys), "batch": 1024})
    key_list = [tuple(int(v) for v in k) for k in keys]
    started = time.perf_counter()
    for i in range(0, len(key_list), batch):
        request(session, Keys().memo(SPEC.name, "lookup"),
                Lookup(SPEC.name, tuple(key_list[i:i + batch])).encode(), 10.0)
    seconds = time.perf_counter() - started
    rows.append({"figure": "batched look-ups over zenoh", "per_s": round(len(key_list) / seconds),
                 "keys": len(key_list), "batch": batch, "target_per_s": 100_000})
    with MemoClient(session, SPEC, preload=True, prefetch=False) as reader:
        started = time.perf_counter()
        hits = sum(reader.peek(k) is not None for k in key_list)
        seconds = time.perf_counter() - started
        rows.append({"figure": "local cache hits", "per_s": round(len(key_list) / seconds),
                     "hits": hits, "keys": len(key_list)})
    on_disk = sum(p.stat().st_size for p in db.parent.glob(db.name + "*"))
    rows.append({"figure": "bytes per entry on disk", "bytes": round(on_disk / len(key_list), 1),
                 "entries": len(key_list), "db_files_bytes": on_disk})
    rows.append({"figure": "process resident memory", "rss_mib": _rss_mib(), "pid": os.getpid()})
    return rows


def _rss_mib() -> float:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return round(int(line.split()[1]) / 1024, 1)
    return float("nan")


if __name__ == "__main__":
    sys.exit(main())
