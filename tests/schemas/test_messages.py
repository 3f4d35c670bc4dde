"""Every message round-trips, and every kind of bad field is refused with a reason."""

from __future__ import annotations

from typing import Any

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas import (
    MAX_BATCH,
    MAX_PROGRAM_TOKENS,
    PROTOCOL_VERSION,
    REACHING,
    Ack,
    ErrorReply,
    Job,
    JobBatch,
    JobRequest,
    Result,
    ResultBatch,
    SchemaError,
    Status,
)

PROGRAM = ("IF-AND", "Closer", "See", "Sp", "IF-NOT", "HitPT", "Ep", "Em")


def body_of(message: Any) -> dict[str, Any]:
    return msgpack.unpackb(message.encode())


def encode(body: dict[str, Any]) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def status(**changes: Any) -> Status:
    values: dict[str, Any] = dict(
        run="run-1", task="reaching", env="A", state="running", seed=42, evaluations=400,
        generations=2.0, best_fitness=991.25, best_program="(IF See Sp Sm)", solved=False,
        population=200, workers=3, leased=5, queued=1, requeued=2, duplicates=1, late=0,
        rejected=4, wall_s=12.5, stop_reason="")
    values.update(changes)
    return Status(**values)


def job_batch(**changes: Any) -> JobBatch:
    values: dict[str, Any] = dict(
        run="run-1", task="reaching", env="A", world="format 1\nimage 320 240\n", budget=200,
        lease_s=60.0, jobs=(Job("run-1/0", PROGRAM), Job("run-1/1", ("Sp",))), retry_s=0.5,
        done=False)
    values.update(changes)
    return JobBatch(**values)


def result(**changes: Any) -> Result:
    values: dict[str, Any] = dict(job_id="run-1/0", program=PROGRAM, fitness=812.5,
                                  distance=187.5, moves=200, solved=False, eval_s=0.02,
                                  robot_s=200.0)
    values.update(changes)
    return Result(**values)


SAMPLES: list[Any] = [
    JobRequest(worker="w1"),
    JobRequest(worker="arm_3.lab-2", task="reaching", space="arm3-A-ideal", physical=True,
               max_jobs=MAX_BATCH, renew=("run-1/0", "run-1/1")),
    JobRequest(worker="w1", max_jobs=0, renew=("run-1/0",)),
    job_batch(),
    job_batch(jobs=(), retry_s=2.0),
    job_batch(jobs=(), done=True),
    ResultBatch(worker="w1", results=(result(),)),
    ResultBatch(worker="w1", results=(result(fitness=1000.0, distance=1.5, solved=True),
                                      result(job_id="run-1/1", program=("Sp",), fitness=-5.0))),
    Ack(),
    Ack(accepted=("a",), duplicate=("b", "c"), late=("d",)),
    status(),
    status(state="done", solved=True, stop_reason="solved", best_fitness=1000.0),
    status(best_fitness=-1e9, best_program="", evaluations=0, generations=0.0),
    status(seed=-(2**63)),
    status(seed=2**64 - 1),
    ErrorReply(reason="field 'worker' must be a name"),
    ErrorReply(reason="other major version", code="version",
               details={"peer": [2, 0], "ours": list(PROTOCOL_VERSION), "note": None}),
]


@pytest.mark.parametrize("message", SAMPLES, ids=lambda m: type(m).__name__)
def test_every_message_round_trips(message: Any) -> None:
    payload = message.encode()
    assert isinstance(payload, bytes)
    assert type(message).decode(payload) == message
    assert body_of(message)["type"] == message.TYPE
    assert body_of(message)["v"] == list(PROTOCOL_VERSION)


def test_optional_fields_take_their_defaults() -> None:
    v = list(PROTOCOL_VERSION)
    request = JobRequest.decode(encode({"v": v, "type": "job_request", "worker": "w"}))
    assert request == JobRequest(worker="w")
    assert (request.task, request.space, request.physical, request.max_jobs, request.renew) == (
        "reaching", "", False, 1, ())
    assert Ack.decode(encode({"v": v, "type": "ack"})) == Ack()
    error = ErrorReply.decode(encode({"v": v, "type": "error", "reason": "r"}))
    assert (error.code, error.details) == ("bad_request", {})
    batch = job_batch(jobs=())
    minimal = {k: value for k, value in body_of(batch).items()
               if k not in ("jobs", "retry_s", "done")}
    assert JobBatch.decode(encode(minimal)) == batch.__class__(
        **{**batch.__dict__, "retry_s": 0.0, "done": False})
    bare = {"job_id": "j", "program": ["Sp"], "fitness": 1.0}
    decoded = ResultBatch.decode(encode({"v": v, "type": "result_batch", "worker": "w",
                                         "results": [bare]}))
    assert decoded.results == (Result("j", ("Sp",), 1.0),)
    no_reason = {k: value for k, value in body_of(status()).items() if k != "stop_reason"}
    assert Status.decode(encode(no_reason)).stop_reason == ""


def test_integers_are_accepted_where_numbers_are_expected() -> None:
    body = body_of(job_batch())
    body["lease_s"] = 30
    assert JobBatch.decode(encode(body)).lease_s == 30.0


# --- hypothesis round trips --------------------------------------------------------------------

NAMES = st.from_regex(r"[A-Za-z0-9._-]{1,64}", fullmatch=True)
IDS = st.text(max_size=128)
TOKENS = st.sampled_from([
    ("Sp",), ("OnTarget",), ("IF", "See", "Sp", "Sm"), PROGRAM,
    ("IF-OR", "HitPT", "HitNT", "Wm", "IF", "Farther", "Ep", "Wp"),
])


def floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


RESULTS = st.builds(Result, job_id=IDS, program=TOKENS, fitness=floats(-1e9, 1e9),
                    distance=floats(0, 1e9), moves=st.integers(0, 10**12),
                    solved=st.booleans(), eval_s=floats(0, 1e9), robot_s=floats(0, 1e9))
MESSAGES = st.one_of(
    st.builds(JobRequest, worker=NAMES, task=st.text(max_size=32), space=st.text(max_size=128),
              physical=st.booleans(), max_jobs=st.integers(0, MAX_BATCH),
              renew=st.lists(IDS, max_size=8).map(tuple)),
    st.builds(JobBatch, run=NAMES, task=st.text(max_size=32), env=st.text(max_size=64),
              world=st.text(max_size=300), budget=st.integers(1, 1_000_000),
              lease_s=floats(0, 86400), retry_s=floats(0, 3600), done=st.booleans(),
              jobs=st.lists(st.builds(Job, job_id=IDS, program=TOKENS), max_size=5).map(tuple)),
    st.builds(ResultBatch, worker=NAMES, results=st.lists(RESULTS, min_size=1, max_size=5)
              .map(tuple)),
    st.builds(Ack, accepted=st.lists(IDS, max_size=5).map(tuple),
              duplicate=st.lists(IDS, max_size=5).map(tuple),
              late=st.lists(IDS, max_size=5).map(tuple)),
    st.builds(Status, run=NAMES, task=st.text(max_size=32), env=st.text(max_size=64),
              state=st.sampled_from(["running", "done"]), seed=st.integers(-(2**63), 2**64 - 1),
              evaluations=st.integers(0, 10**12), generations=floats(0, 1e9),
              best_fitness=floats(-1e9, 1e9), best_program=st.text(max_size=200),
              solved=st.booleans(), population=st.integers(0, 10**12),
              workers=st.integers(0, 10**12), leased=st.integers(0, 10**12),
              queued=st.integers(0, 10**12), requeued=st.integers(0, 10**12),
              duplicates=st.integers(0, 10**12), late=st.integers(0, 10**12),
              rejected=st.integers(0, 10**12), wall_s=floats(0, 1e9),
              stop_reason=st.sampled_from(["", "solved", "stagnation", "budget"])),
    st.builds(ErrorReply, reason=st.text(max_size=4096),
              code=st.sampled_from(["bad_request", "version", "unknown_run", "unavailable",
                                   "internal"]),
              details=st.dictionaries(st.text(max_size=8),
                                      st.integers(-5, 5) | st.text(max_size=5), max_size=4)),
)


@settings(max_examples=300, deadline=None)
@given(MESSAGES)
def test_generated_messages_round_trip(message: Any) -> None:
    assert type(message).decode(message.encode()) == message


# --- bad fields --------------------------------------------------------------------------------


def refuse(message: Any, match: str, **changes: Any) -> SchemaError:
    """Apply ``changes`` to the encoded body (a value of ``...`` deletes the field)."""
    body = body_of(message)
    for key, value in changes.items():
        if value is ...:
            del body[key]
        else:
            body[key] = value
    with pytest.raises(SchemaError, match=match or None) as caught:
        type(message).decode(encode(body))
    return caught.value


REQUEST = JobRequest(worker="w1", renew=("a",))
BATCH = job_batch()
RESULTS_IN = ResultBatch(worker="w1", results=(result(),))
ACK = Ack(accepted=("a",))
STATUS = status()
ERROR = ErrorReply(reason="r", code="internal")

MISSING = [
    (REQUEST, "worker"),
    *[(BATCH, k) for k in ("run", "task", "env", "world", "budget", "lease_s")],
    *[(RESULTS_IN, k) for k in ("worker", "results")],
    *[(STATUS, k) for k in ("run", "task", "env", "state", "seed", "evaluations", "generations",
                            "best_fitness", "best_program", "solved", "population", "workers",
                            "leased", "queued", "requeued", "duplicates", "late", "rejected",
                            "wall_s")],
    (ERROR, "reason"),
]


@pytest.mark.parametrize(("message", "key"), MISSING,
                         ids=[f"{type(m).__name__}.{k}" for m, k in MISSING])
def test_a_missing_required_field_is_refused(message: Any, key: str) -> None:
    error = refuse(message, f"missing field '{key}'", **{key: ...})
    assert key in error.reason


WRONG_TYPE = [
    (REQUEST, "worker", 5), (REQUEST, "task", ["reaching"]), (REQUEST, "space", None),
    (REQUEST, "physical", 1), (REQUEST, "physical", "yes"), (REQUEST, "max_jobs", 1.0),
    (REQUEST, "max_jobs", True), (REQUEST, "max_jobs", "4"), (REQUEST, "renew", "a"),
    (REQUEST, "renew", [1]), (REQUEST, "renew", {"a": 1}),
    (BATCH, "run", 1), (BATCH, "budget", 200.0), (BATCH, "budget", "200"),
    (BATCH, "lease_s", "60"), (BATCH, "lease_s", None), (BATCH, "lease_s", False),
    (BATCH, "jobs", {"job_id": "a"}), (BATCH, "jobs", ["a"]), (BATCH, "done", 0),
    (BATCH, "world", b"format 1"), (BATCH, "retry_s", [1.0]),
    (RESULTS_IN, "worker", b"w1"), (RESULTS_IN, "results", "r"), (RESULTS_IN, "results", [1]),
    (ACK, "accepted", "a"), (ACK, "late", [None]), (ACK, "duplicate", [1, 2]),
    (STATUS, "state", 1), (STATUS, "seed", 1.5), (STATUS, "evaluations", 2.0),
    (STATUS, "solved", None), (STATUS, "best_program", ["Sp"]), (STATUS, "wall_s", "1"),
    (STATUS, "workers", True), (STATUS, "stop_reason", 0),
    (ERROR, "reason", 1), (ERROR, "code", 1), (ERROR, "details", [1]),
    (ERROR, "details", "text"),
]


@pytest.mark.parametrize(("message", "key", "value"), WRONG_TYPE,
                         ids=[f"{type(m).__name__}.{k}={v!r}" for m, k, v in WRONG_TYPE])
def test_a_field_of_the_wrong_type_is_refused(message: Any, key: str, value: Any) -> None:
    error = refuse(message, "", **{key: value})
    assert key in error.reason


OUT_OF_RANGE = [
    (REQUEST, "max_jobs", -1), (REQUEST, "max_jobs", MAX_BATCH + 1),
    (BATCH, "budget", 0), (BATCH, "budget", 1_000_001), (BATCH, "budget", -200),
    (BATCH, "lease_s", -0.5), (BATCH, "lease_s", 86400.5), (BATCH, "retry_s", -1.0),
    (BATCH, "retry_s", 3601.0),
    (STATUS, "evaluations", -1), (STATUS, "population", -5), (STATUS, "generations", -0.1),
    (STATUS, "best_fitness", 1e9 + 1), (STATUS, "best_fitness", -2e9), (STATUS, "wall_s", -1.0),
    (STATUS, "leased", 10**12 + 1), (STATUS, "state", "paused"),
]


@pytest.mark.parametrize(("message", "key", "value"), OUT_OF_RANGE,
                         ids=[f"{type(m).__name__}.{k}={v!r}" for m, k, v in OUT_OF_RANGE])
def test_a_number_out_of_range_is_refused(message: Any, key: str, value: Any) -> None:
    error = refuse(message, "", **{key: value})
    assert key in error.reason


RESULT_OUT_OF_RANGE = [
    ("fitness", 1e9 + 1), ("fitness", -1e9 - 1), ("distance", -0.001), ("moves", -1),
    ("moves", 10**12 + 1), ("eval_s", -1.0), ("robot_s", -1.0), ("distance", 2e9),
]
NOT_FINITE = [float("nan"), float("inf"), float("-inf")]


@pytest.mark.parametrize(("key", "value"), RESULT_OUT_OF_RANGE)
def test_a_result_number_out_of_range_is_refused(key: str, value: Any) -> None:
    bad = {**body_of(RESULTS_IN)["results"][0], key: value}
    error = refuse(RESULTS_IN, rf"results\[0\]: field '{key}'", results=[bad])
    assert "number" in error.reason or "integer" in error.reason


@pytest.mark.parametrize("value", NOT_FINITE, ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("key", ["fitness", "distance", "eval_s", "robot_s"])
def test_a_result_number_that_is_not_finite_is_refused(key: str, value: float) -> None:
    bad = {**body_of(RESULTS_IN)["results"][0], key: value}
    refuse(RESULTS_IN, f"field '{key}' must be a finite number", results=[bad])


@pytest.mark.parametrize("value", NOT_FINITE, ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize(("message", "key"), [
    (BATCH, "lease_s"), (BATCH, "retry_s"), (STATUS, "best_fitness"), (STATUS, "generations"),
    (STATUS, "wall_s")])
def test_a_number_that_is_not_finite_is_refused(message: Any, key: str, value: float) -> None:
    refuse(message, f"field '{key}' must be a finite number", **{key: value})


OVERSIZED_STRINGS = [
    (REQUEST, "worker", 65), (REQUEST, "task", 33), (REQUEST, "space", 129),
    (BATCH, "task", 33), (BATCH, "env", 65), (BATCH, "world", 65537),
    (STATUS, "best_program", 65537), (STATUS, "stop_reason", 33), (STATUS, "state", 17),
    (ERROR, "reason", 4097), (ERROR, "code", 33),
]


@pytest.mark.parametrize(("message", "key", "length"), OVERSIZED_STRINGS,
                         ids=[f"{type(m).__name__}.{k}" for m, k, _ in OVERSIZED_STRINGS])
def test_an_oversized_string_is_refused(message: Any, key: str, length: int) -> None:
    refuse(message, f"field '{key}' must be a string of at most {length - 1} characters",
           **{key: "a" * length})
    if key not in ("state",):
        assert type(message).decode(encode({**body_of(message), key: "a" * (length - 1)}))


def test_oversized_ids_are_refused() -> None:
    long_id = "j" * 129
    refuse(REQUEST, "'renew' must hold job ids", renew=[long_id])
    job = {"job_id": long_id, "program": ["Sp"]}
    refuse(BATCH, r"jobs\[0\]: field 'job_id'", jobs=[job])
    bad = {**body_of(RESULTS_IN)["results"][0], "job_id": long_id}
    refuse(RESULTS_IN, r"results\[0\]: field 'job_id'", results=[bad])


def test_oversized_arrays_are_refused() -> None:
    many = [f"j{i}" for i in range(MAX_BATCH + 1)]
    refuse(REQUEST, f"'renew' must be an array of at most {MAX_BATCH} items", renew=many)
    for key in ("accepted", "duplicate", "late"):
        refuse(ACK, f"'{key}' must be an array of at most {MAX_BATCH}", **{key: many})
    jobs = [{"job_id": j, "program": ["Sp"]} for j in many]
    refuse(BATCH, f"'jobs' must be an array of at most {MAX_BATCH}", jobs=jobs)
    results = [{**body_of(RESULTS_IN)["results"][0], "job_id": j} for j in many]
    refuse(RESULTS_IN, f"'results' must be an array of at most {MAX_BATCH}", results=results)
    # exactly the limit is fine
    assert len(JobRequest.decode(encode({**body_of(REQUEST), "renew": many[:-1]})).renew) == \
        MAX_BATCH


def test_an_empty_result_batch_is_refused() -> None:
    refuse(RESULTS_IN, "'results' is empty", results=[])


BAD_NAMES = ["", "a/b", "w*", "w?", "two words", "x" * 65, "wörker", "$", "w\n", "**"]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_a_bad_name_is_refused(name: str) -> None:
    refuse(REQUEST, "'worker'", worker=name)
    refuse(RESULTS_IN, "'worker'", worker=name)
    refuse(BATCH, "'run'", run=name)
    refuse(STATUS, "'run'", run=name)


BAD_PROGRAMS = [
    (["IF", "Sp"], "incomplete"),
    (["Sp", "Sm"], "left over"),
    (["Jump"], "unknown primitive 'Jump'"),
    ([], "non-empty array"),
    ([1], "unknown primitive 'int'"),
    ("(IF See Sp Sm)", "must be an array"),
    ({"IF": ["See", "Sp", "Sm"]}, "must be an array"),
    (["IF"] * 17 + ["Sp"] + ["Sm", "Ep"] * 17, "deeper than the limit"),
    (["Sp"] * (MAX_PROGRAM_TOKENS + 1), f"at most {MAX_PROGRAM_TOKENS}"),
]


@pytest.mark.parametrize(("program", "reason"), BAD_PROGRAMS,
                         ids=[r for _, r in BAD_PROGRAMS])
def test_an_invalid_or_oversized_program_is_refused(program: Any, reason: str) -> None:
    refuse(BATCH, reason, jobs=[{"job_id": "j", "program": program}])
    bad = {**body_of(RESULTS_IN)["results"][0], "program": program}
    refuse(RESULTS_IN, reason, results=[bad])


def test_program_errors_say_where_in_the_message() -> None:
    jobs = [{"job_id": "j0", "program": ["Sp"]}, {"job_id": "j1", "program": ["IF", "Sp"]}]
    error = refuse(BATCH, r"jobs\[1\]\.program", jobs=jobs)
    assert "position 2" in error.reason


def test_the_largest_program_is_accepted() -> None:
    internal = (MAX_PROGRAM_TOKENS - 1) // 3
    tokens: list[str] = []

    def emit(node: int) -> None:
        if node >= internal:
            tokens.append("Sp")
            return
        tokens.append("IF")
        for child in range(3 * node + 1, 3 * node + 4):
            emit(child)

    emit(0)
    assert len(tokens) == MAX_PROGRAM_TOKENS
    decoded = JobBatch.decode(job_batch(jobs=(Job("j", tuple(tokens)),)).encode())
    assert decoded.jobs[0].program == tuple(tokens)
    assert all(t in REACHING for t in decoded.jobs[0].program)


def test_job_and_result_entries_must_be_maps() -> None:
    refuse(BATCH, r"jobs\[0\] must be a map", jobs=[["j", ["Sp"]]])
    refuse(RESULTS_IN, r"results\[0\] must be a map", results=["j"])


def test_a_job_without_an_id_or_program_is_refused() -> None:
    refuse(BATCH, "missing field 'job_id'", jobs=[{"program": ["Sp"]}])
    refuse(BATCH, "missing field 'program'", jobs=[{"job_id": "j"}])
    for key in ("job_id", "program", "fitness"):
        bad = {k: v for k, v in body_of(RESULTS_IN)["results"][0].items() if k != key}
        refuse(RESULTS_IN, f"missing field '{key}'", results=[bad])


# --- the encoders write every field -----------------------------------------------------------


def _field_names(message: Any) -> list[str]:
    import dataclasses

    return [f.name for f in dataclasses.fields(message)]


@pytest.mark.parametrize("message", [
    JobRequest(worker="w1", task="reaching", space="arm-A", physical=True, max_jobs=5,
               renew=("r.0.1",), release=("r.0.2",)),
    JobBatch(run="r", task="reaching", env="A", world="w", budget=40, lease_s=2.5,
             jobs=(Job("r.0.1", PROGRAM),), retry_s=0.5, done=True),
    Ack(accepted=("a",), duplicate=("b",), late=("c",)),
], ids=lambda m: type(m).__name__)
def test_every_field_travels_under_its_name_in_field_order(message: Any) -> None:
    body = body_of(message)
    assert [k for k in body if k not in ("v", "type")] == _field_names(message)
    assert type(message).decode(message.encode()) == message


def test_every_result_field_travels_under_its_name() -> None:
    result = Result(job_id="r.0.1", program=PROGRAM, fitness=-3.5, distance=12.0, moves=7,
                    solved=True, eval_s=0.25, robot_s=1.5)
    body = body_of(ResultBatch(worker="w1", results=(result,)))
    assert list(body["results"][0]) == _field_names(result)
    assert ResultBatch.decode(ResultBatch(worker="w1", results=(result,)).encode()).results == \
        (result,)


def test_unknown_keys_of_a_newer_minor_version_change_nothing() -> None:
    job = {"job_id": "r.0.1", "program": list(PROGRAM)}
    result = {"job_id": "r.0.1", "program": list(PROGRAM), "fitness": 2.0}
    batch = {"v": [1, 9], "type": "job_batch", "run": "r", "task": "reaching", "env": "A",
             "world": "w", "budget": 4, "lease_s": 1.0}
    plain = JobBatch.decode(encode({**batch, "jobs": [job]}))
    extended = JobBatch.decode(encode({**batch, "jobs": [{**job, "priority": 3}]}))
    assert plain == extended
    hand_in = {"v": [1, 9], "type": "result_batch", "worker": "w"}
    assert ResultBatch.decode(encode({**hand_in, "results": [result]})) == \
        ResultBatch.decode(encode({**hand_in, "results": [{**result, "extra": [1, 2]}]}))


def test_a_result_echoing_the_issued_program_takes_it_and_any_other_is_validated() -> None:
    issued = {"r.0.1": PROGRAM}
    echo = ResultBatch(worker="w", results=(Result("r.0.1", PROGRAM, 1.0),)).encode()
    decoded = ResultBatch.decode(echo, issued=issued.get)
    assert decoded.results[0].program is PROGRAM  # the issued tokens, not a second copy
    changed = {"v": [1, 1], "type": "result_batch", "worker": "w",
               "results": [{"job_id": "r.0.1", "program": ["IF", "Sp"], "fitness": 1.0}]}
    with pytest.raises(SchemaError, match=r"results\[0\]\.program"):
        ResultBatch.decode(encode(changed), issued=issued.get)
    unknown = {**changed, "results": [{**changed["results"][0], "job_id": "r.0.9"}]}
    with pytest.raises(SchemaError, match="incomplete"):
        ResultBatch.decode(encode(unknown), issued=issued.get)
