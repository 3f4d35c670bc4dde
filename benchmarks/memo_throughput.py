"""Memo store throughput: batched look-ups over zenoh, local cache hits, durable writes, size.

    python benchmarks/memo_throughput.py --json [--entries 20000] [--batch 4096] [--dof 3]

A store (MemoService on a SQLite file in WAL mode) and clients on a router on loopback, in one
process. The look-ups are timed both ways in the same run: memo protocol 1.1 (packed keys in,
columns out, decoded into a MemoClient's cache) and memo protocol 1.0 (a map per key and per
entry, the reply decoded into Entry objects). Prints one JSON line per figure.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

from memo_store import (
    MAX_GRID,
    Entries,
    Lookup,
    MemoClient,
    MemoService,
    MemoStorage,
    SpaceSpec,
    request,
)
from schemas import Keys, free_endpoint, open_session

TARGET_PER_S = 100_000
"""Batched look-ups per second over zenoh the store must sustain."""


def _spec(dof: int) -> SpaceSpec:
    return SpaceSpec(name=f"arm{dof}.bench.ideal.sim", model=f"arm{dof}", world="bench", dof=dof)


def _keys(spec: SpaceSpec, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` distinct random keys, shape ``(count, dof)`` (no array of the capacity)."""
    flat = np.unique(rng.integers(0, spec.capacity, size=2 * count))[:count]
    rng.shuffle(flat)
    digits = [(flat // spec.positions ** p) % spec.positions for p in range(spec.dof)]
    return np.stack(digits[::-1], axis=1)


def _observations(client: MemoClient, keys: np.ndarray) -> list[Any]:
    points = [(160.0, 228.0), (160.0, 158.0), (160.0, 103.0), (160.0, 63.0)]
    return [client.new_observation(tuple(int(v) for v in key), points, False, True, 50.0,
                                   "bench", False) for key in keys]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--entries", type=int, default=20_000)
    parser.add_argument("--batch", type=int, default=4096, help="keys per look-up query")
    parser.add_argument("--dof", type=int, default=3, help="joints of the synthetic arm space")
    parser.add_argument("--passes", type=int, default=3, help="timed passes over the keys")
    parser.add_argument("--json", action="store_true", help="JSON lines (the default)")
    args = parser.parse_args()
    spec = _spec(args.dof)
    keys = _keys(spec, args.entries, np.random.default_rng(1))
    endpoint = free_endpoint()
    with tempfile.TemporaryDirectory() as tmp, open_session("router", listen=[endpoint]), \
            open_session("client", connect=[endpoint]) as server_session, \
            open_session("client", connect=[endpoint]) as session:
        db = Path(tmp) / "memo.sqlite"
        storage = MemoStorage(db)
        service = MemoService(server_session, storage).start()
        try:
            rows = _measure(session, storage, spec, keys, args, db)
        finally:
            service.close()
            storage.close()
    for row in rows:
        print(json.dumps(row))
    return 0


def _measure(session: Any, storage: MemoStorage, spec: SpaceSpec, keys: np.ndarray,
             args: argparse.Namespace, db: Path) -> list[dict[str, Any]]:
    rows = [_machine(), _writes(session, spec, keys)]
    rows += _lookups(session, spec, keys, args.batch, args.passes)
    rows += _cache(session, spec, keys)
    index_bytes = storage.index_bytes(spec.name)
    rows.append({"figure": "bytes per entry in the store's index",
                 "bytes": round(index_bytes / len(keys), 1), "entries": len(keys),
                 "index_bytes": index_bytes})
    again = MemoStorage(db)  # what a restarted store does before its first answer
    started = time.perf_counter()
    again.index_bytes(spec.name)
    seconds = time.perf_counter() - started
    again.close()
    rows.append({"figure": "index built from SQLite at start", "per_s": round(len(keys) / seconds),
                 "entries": len(keys), "seconds": round(seconds, 3)})
    on_disk = sum(p.stat().st_size for p in db.parent.glob(db.name + "*"))
    rows.append({"figure": "bytes per entry on disk", "bytes": round(on_disk / len(keys), 1),
                 "entries": len(keys), "db_files_bytes": on_disk})
    rows.append({"figure": "process resident memory", "rss_mib": _rss_mib(), "pid": os.getpid()})
    return rows


def _writes(session: Any, spec: SpaceSpec, keys: np.ndarray) -> dict[str, Any]:
    with MemoClient(session, spec, preload=False, prefetch=False) as writer:
        observations = _observations(writer, keys)
        started = time.perf_counter()
        for i in range(0, len(observations), 1024):
            writer.record_many(observations[i:i + 1024])
        assert writer.flush()
        seconds = time.perf_counter() - started
    return {"figure": "durable acknowledged writes", "per_s": round(len(keys) / seconds),
            "observations": len(keys), "batch": 1024, "dof": spec.dof}


def _lookups(session: Any, spec: SpaceSpec, keys: np.ndarray, batch: int, passes: int
             ) -> list[dict[str, Any]]:
    """Both protocol versions over the same keys, alternating passes so load hits both."""
    key_list = [tuple(int(v) for v in k) for k in keys]
    lookup_key = Keys().memo(spec.name, "lookup")
    columns_s = maps_s = 0.0
    found = 0
    for _ in range(passes):
        with MemoClient(session, spec, preload=False, prefetch=False) as reader:
            started = time.perf_counter()
            for i in range(0, len(keys), batch):
                found += int(reader.fetch(keys[i:i + batch]).sum())
            columns_s += time.perf_counter() - started
        started = time.perf_counter()
        for i in range(0, len(key_list), batch):
            payload = request(session, lookup_key,
                              Lookup(spec.name, tuple(key_list[i:i + batch])).encode(), 10.0)
            Entries.decode(payload, spec)
        maps_s += time.perf_counter() - started
    total = passes * len(keys)
    assert found == total, f"{found} of {total} keys found"
    columns_per_s = total / columns_s
    return [{"figure": "batched look-ups over zenoh", "per_s": round(columns_per_s),
             "protocol": "memo 1.1 columns, into the client cache", "keys": total,
             "batch": batch, "dof": spec.dof, "target_per_s": TARGET_PER_S,
             "meets_target": columns_per_s >= TARGET_PER_S},
            {"figure": "batched look-ups over zenoh", "per_s": round(total / maps_s),
             "protocol": "memo 1.0 entry maps, decoded to entries", "keys": total,
             "batch": batch, "dof": spec.dof, "columns_over_maps": round(maps_s / columns_s, 1)}]


def _cache(session: Any, spec: SpaceSpec, keys: np.ndarray) -> list[dict[str, Any]]:
    key_list = [tuple(int(v) for v in k) for k in keys]
    rows = []
    with MemoClient(session, spec, preload=True, prefetch=False) as reader:
        for label in ("first read of each entry (built from columns)", "warm"):
            started = time.perf_counter()
            hits = sum(reader.peek(k) is not None for k in key_list)
            seconds = time.perf_counter() - started
            rows.append({"figure": "local cache hits", "per_s": round(len(key_list) / seconds),
                         "pass": label, "hits": hits, "keys": len(key_list)})
    # memory on another client, traced (tracing slows what it watches: not timed)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    reader = MemoClient(session, spec, preload=True, prefetch=False)
    held = tracemalloc.get_traced_memory()[0] - before
    reader.cached()  # every entry as an Entry object from now on
    built = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    grid = reader.free_grid().nbytes if spec.capacity <= MAX_GRID else 0
    reader.close()
    rows.append({"figure": "bytes per entry in the client cache",
                 "bytes_as_columns": round((held - grid) / len(keys), 1),
                 "bytes_as_entries": round((built - grid) / len(keys), 1),
                 "entries": len(keys), "free_grid_bytes": grid,
                 "note": "as columns: after the preload; as entries: after every entry was "
                         "read; the known-free grid (one byte per key of the space, for the "
                         "roadmap) is left out"})
    return rows


def _machine() -> dict[str, Any]:
    return {"figure": "machine", "cpus": os.cpu_count(), "load_1min": round(os.getloadavg()[0], 2)}


def _rss_mib() -> float:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return round(int(line.split()[1]) / 1024, 1)
    return float("nan")


if __name__ == "__main__":
    sys.exit(main())
