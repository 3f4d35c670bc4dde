"""Fuzz every decoder of the wire, and every queryable of a live coordinator over zenoh.

    python benchmarks/fuzz.py --json [--cases 10000] [--zenoh-cases 2000]

Prints one JSON line per decoder (cases, accepted, rejected, crashed) and per queryable
(cases, error replies, ok replies, no reply, state changed). A crash is any exception other
than the decoder's own SchemaError / WorldFileError.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgpack

from robot_agents import WorldFileError, parse_world
from schemas import (
    Ack,
    ErrorReply,
    Job,
    JobBatch,
    JobRequest,
    Program,
    Result,
    ResultBatch,
    SchemaError,
    Status,
)

VALID: dict[str, bytes] = {
    "job_request": JobRequest(worker="w1", max_jobs=4, renew=("r.0.1",)).encode(),
    "job_batch": JobBatch(run="r", task="reaching", env="A", world="format 1\n", budget=200,
                          lease_s=30.0, jobs=(Job("r.0.1", ("IF", "See", "Sp", "Sm")),)).encode(),
    "result_batch": ResultBatch(worker="w1", results=(
        Result("r.0.1", ("IF", "See", "Sp", "Sm"), 900.0, 100.0, 200),)).encode(),
    "ack": Ack(accepted=("r.0.1",)).encode(),
    "status": Status(run="r", task="reaching", env="A", state="running", seed=1,
                     evaluations=3, generations=0.1, best_fitness=1.0, best_program="Sp",
                     solved=False, population=200, workers=1, leased=0, queued=0, requeued=0,
                     duplicates=0, late=0, rejected=0, wall_s=1.0).encode(),
    "error": ErrorReply("x").encode(),
}
DECODERS: dict[str, Callable[[bytes], Any]] = {
    "job_request": JobRequest.decode, "job_batch": JobBatch.decode,
    "result_batch": ResultBatch.decode, "ack": Ack.decode, "status": Status.decode,
    "error": ErrorReply.decode,
}
WEIRD: list[Any] = [None, True, -1, 0, 2**64 - 1, -(2**63), 1e308, float("nan"), float("inf"), "",
                    "x" * 70000, b"\x00" * 10, [], [[]] * 5, {}, {"a": {"b": {"c": []}}},
                    ["IF"] * 2000, "a b", "../..", "é"]


def mutants(rng: random.Random, valid: bytes) -> Iterator[bytes]:
    """An endless stream of bad inputs derived from one valid message."""
    body = msgpack.unpackb(valid, raw=False)
    kinds = [_random_bytes, _truncated, _bit_flipped, _field_swapped, _field_dropped,
             _version_changed, _deep, _oversized]
    while True:
        yield rng.choice(kinds)(rng, valid, dict(body))


def _random_bytes(rng: random.Random, valid: bytes, body: dict[str, Any]) -> bytes:
    return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 64)))


def _truncated(rng: random.Random, valid: bytes, body: dict[str, Any]) -> bytes:
    return valid[: rng.randint(0, len(valid) - 1)]


def _bit_flipped(rng: random.Random, valid: bytes, body: dict[str, Any]) -> bytes:
    data = bytearray(valid)
    for _ in range(rng.randint(1, 4)):
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    return bytes(data)


def _field_swapped(rng: random.Random, valid: bytes, body: dict[str, Any]) -> bytes:
    body[rng.choice(sorted(body))] = rng.choice(WEIRD)
    return msgpack.packb(body, use_bin_type=True)


def _field_dropped(rng: random.Random, valid: bytes, body: dict[str, Any]) -> bytes:
    body.pop(rng.choice(sorted(body)))
    return msgpack.packb(body, use_bin_type=True)


def _version_changed(rng: random.Random, valid: bytes, body: dict[str, Any]) -> bytes:
    body["v"] = rng.choice([[0, 0], [2, 0], [1], "1.0", None, [1, -1], [True, 0], [99, 99]])
    return msgpack.packb(body, use_bin_type=True)


def _deep(rng: random.Random, valid: bytes, body: dict[str, Any]) -> bytes:
    nested: Any = []
    for _ in range(rng.randint(10, 400)):
        nested = [nested]
    body[rng.choice(sorted(body))] = nested
    return msgpack.packb(body, use_bin_type=True)


def _oversized(rng: random.Random, valid: bytes, body: dict[str, Any]) -> bytes:
    key = rng.choice(sorted(body))
    body[key] = rng.choice(["x" * rng.randint(300, 100_000), list(range(rng.randint(300, 5000)))])
    return msgpack.packb(body, use_bin_type=True)


def fuzz_decoder(name: str, decode: Callable[[bytes], Any], errors: tuple[type, ...],
                 cases: Iterator[Any], count: int) -> dict[str, Any]:
    accepted = rejected = 0
    crashes: list[str] = []
    started = time.perf_counter()
    for _, case in zip(range(count), cases, strict=False):
        try:
            decode(case)
            accepted += 1
        except errors:
            rejected += 1
        except Exception as exc:
            crashes.append(f"{type(exc).__name__}: {exc}"[:200])
    return {"target": name, "kind": "decoder", "cases": count, "accepted": accepted,
            "rejected": rejected, "crashed": len(crashes), "crash_examples": crashes[:3],
            "seconds": round(time.perf_counter() - started, 3)}


def program_texts(rng: random.Random) -> Iterator[str]:
    words = ["(", ")", "IF", "IF-AND", "IF-OR", "IF-NOT", "Sp", "Sm", "See", "Closer", "Foo",
             "((", "))", " ", "\n", "é"]
    while True:
        yield "".join(rng.choice(words) + rng.choice(["", " "]) for _ in range(rng.randint(0, 80)))


def token_arrays(rng: random.Random) -> Iterator[Any]:
    names = ["IF", "IF-AND", "IF-OR", "IF-NOT", "Sp", "Sm", "See", "Closer", "x", 1, None]
    while True:
        yield [rng.choice(names) for _ in range(rng.randint(0, 60))] if rng.random() < 0.9 \
            else rng.choice(WEIRD)


VALID_WORLD = ["format 1", "image 320 240", "base 160 228", "target 100 100 5",
               "start 30 30 30", "steps 200", "obstacle 10 10 40 40"]


def world_texts(rng: random.Random) -> Iterator[str]:
    lines = ["format 1", "format 2", "image 320 240", "image 0 0", "base 160 228",
             "target 100 100 5", "target 1 2", "start 30 30 30", "start 60 0 0", "steps 200",
             "steps -1", "obstacle 10 10 40 40", "obstacle 40 40 10 10", "bogus 1", "links 1 2",
             "image a b", "# comment", "", "steps nan"]
    while True:
        if rng.random() < 0.5:
            yield "\n".join(rng.choice(lines) for _ in range(rng.randint(0, 12)))
            continue
        text = list(VALID_WORLD)
        text[rng.randrange(len(text))] = rng.choice(lines)
        yield "\n".join(text)


def run_decoders(count: int, seed: int) -> list[dict[str, Any]]:
    rng = random.Random(seed)
    rows = [fuzz_decoder(name, DECODERS[name], (SchemaError,), mutants(rng, VALID[name]), count)
            for name in DECODERS]
    rows.append(fuzz_decoder("program_text", Program.from_text, (SchemaError,),
                             program_texts(rng), count))
    rows.append(fuzz_decoder("program_tokens", Program.from_tokens, (SchemaError,),
                             token_arrays(rng), count))
    rows.append(fuzz_decoder("world_file", parse_world, (WorldFileError,), world_texts(rng),
                             count))
    return rows


def run_queryables(count: int, seed: int) -> list[dict[str, Any]]:
    """Fuzz a live coordinator's queryables; its status must not change but for 'rejected'."""
    import tempfile

    from coordinator import CoordinatorService, RunConfig
    from coordinator import GPConfig as GP
    from schemas import free_endpoint, open_session

    rng = random.Random(seed)
    endpoint = free_endpoint()
    rows = []
    with tempfile.TemporaryDirectory() as tmp, open_session("router", listen=[endpoint]), \
            open_session("client", connect=[endpoint]) as server, \
            open_session("client", connect=[endpoint]) as client:
        world = Path(tmp) / "fuzz.world"
        world.write_text("format 1\nimage 320 240\nbase 160 228\ntarget 40 40 5\n"
                         "start 30 30 30\nsteps 50\n")
        config = RunConfig(run="fuzz", env=str(world), gp=GP(population=20))
        service = CoordinatorService(server, config, Path(tmp) / "fuzz")
        import threading

        thread = threading.Thread(target=service.run, daemon=True)
        thread.start()
        time.sleep(0.5)
        for verb, sample in (("jobs", "job_request"), ("results", "result_batch"),
                             ("status", "job_request")):
            rows.append(_fuzz_queryable(client, service, verb, mutants(rng, VALID[sample]),
                                        count))
        service.stop()
        thread.join(10)
    return rows


def _fuzz_queryable(client: Any, service: Any, verb: str, cases: Iterator[bytes],
                    count: int) -> dict[str, Any]:
    """Each error reply must leave the run exactly as it was (but for the 'rejected' count)."""
    errors = oks = silent = changed_on_error = 0
    reasons: dict[str, int] = {}
    first = service.status()
    for _, payload in zip(range(count), cases, strict=False):
        before = _state(service)
        replies = list(client.get(f"evofleet/fuzz/{verb}", payload=payload, timeout=5.0))
        silent += not replies
        for reply in replies:
            if reply.ok is not None:
                oks += 1
                continue
            errors += 1
            changed_on_error += _state(service) != before
            reason = ErrorReply.decode(reply.err.payload.to_bytes()).reason.split(":")[0][:40]
            reasons[reason] = reasons.get(reason, 0) + 1
    return {"target": f"queryable {verb}", "kind": "zenoh", "cases": count,
            "error_replies": errors, "ok_replies": oks, "no_reply": silent,
            "rejected_counted": service.status().rejected - first.rejected,
            "state_changed_on_error": changed_on_error,
            "top_reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])[:5])}


def _state(service: Any) -> tuple[Any, ...]:
    status = service.status()
    return (status.evaluations, status.leased, status.queued, status.best_fitness,
            status.duplicates, status.late)


def run_memo_queryables(count: int, seed: int) -> list[dict[str, Any]]:
    """Fuzz a live memo store's queryables; a refused request must store nothing."""
    import tempfile

    import numpy as np

    from memo_store import (
        FlatLookup,
        Lookup,
        MemoService,
        MemoStorage,
        Observation,
        Observe,
        OpenSpace,
        SpaceSpec,
        StatsRequest,
        query_stats,
        request,
    )
    from schemas import free_endpoint, open_session

    rng = random.Random(seed)
    spec = SpaceSpec(name="arm3.fuzz.ideal.sim", world="fuzz")
    endpoint = free_endpoint()
    points = ((160.0, 228.0), (160.0, 158.0), (160.0, 103.0), (160.0, 63.0))
    valid = {
        "lookup": Lookup(spec.name, ((30, 30, 30), (1, 2, 3))).encode(),
        "observe": Observe(spec.name, (Observation("fuzz:1", (30, 30, 30), points, False, True,
                                                   50.0, "fuzz", False, 1.0),)).encode(),
        "open": OpenSpace(spec).encode(),
    }
    # protocol 1.1: packed look-ups, and observations on the robot's own key
    valid["lookup (columnar)"] = FlatLookup(spec.name, np.array([0, 9], np.int64)).encode()
    valid["observe/fuzz"] = valid["observe"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp, open_session("router", listen=[endpoint]), \
            open_session("client", connect=[endpoint]) as server, \
            open_session("client", connect=[endpoint]) as client:
        service = MemoService(server, MemoStorage(Path(tmp) / "memo.sqlite")).start()
        try:
            request(client, f"evofleet/memo/{spec.name}/open", valid["open"], 5.0)

            def stored() -> tuple[Any, ...]:
                totals = query_stats(client)["totals"]
                return (totals["entries"], totals["observations"], totals["lookups"])

            for label, sample in valid.items():
                verb = label.split(" ")[0]
                row = _fuzz_memo_verb(client, f"evofleet/memo/{spec.name}/{verb}",
                                      mutants(rng, sample), count, stored)
                rows.append({**row, "target": f"queryable {label}"})
            rows.append(_fuzz_memo_verb(client, "evofleet/memo/stats",
                                        mutants(rng, StatsRequest("").encode()), count, stored))
        finally:
            service.close()
    return rows


def _fuzz_memo_verb(client: Any, key: str, cases: Iterator[bytes], count: int,
                    stored: Callable[[], tuple[Any, ...]]) -> dict[str, Any]:
    errors = oks = silent = changed_on_error = 0
    for _, payload in zip(range(count), cases, strict=False):
        before = stored()
        replies = list(client.get(key, payload=payload, timeout=5.0))
        silent += not replies
        for reply in replies:
            if reply.ok is not None:
                oks += 1
                continue
            errors += 1
            ErrorReply.decode(reply.err.payload.to_bytes())  # a reason, in the error format
            changed_on_error += stored() != before
    return {"target": f"queryable {key}", "kind": "zenoh", "cases": count,
            "error_replies": errors, "ok_replies": oks, "no_reply": silent,
            "state_changed_on_error": changed_on_error}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cases", type=int, default=10_000, help="cases per decoder")
    parser.add_argument("--zenoh-cases", type=int, default=1000, help="cases per queryable")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", action="store_true", help="JSON lines (the default)")
    args = parser.parse_args()
    rows = run_decoders(args.cases, args.seed)
    if args.zenoh_cases:
        rows += run_queryables(args.zenoh_cases, args.seed)
        rows += run_memo_queryables(args.zenoh_cases, args.seed)
    for row in rows:
        print(json.dumps(row))
    return 0 if all(r.get("crashed", 0) == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
