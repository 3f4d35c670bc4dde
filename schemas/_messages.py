"""The fleet's messages: job requests and batches, results and acknowledgements, status, errors.

Each is a frozen dataclass with ``encode() -> bytes`` and ``decode(payload)`` which validates
types, ranges and sizes and raises :class:`SchemaError` with the reason. Field by field
documentation for a client written from scratch is in docs/protocol.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from typing import Any, ClassVar

from ._errors import SchemaError
from ._program import MAX_PROGRAM_TOKENS, REACHING, PrimitiveSet, Program
from ._wire import Fields, is_name, pack, unpack

__all__ = [
    "MAX_BATCH",
    "PRIMITIVE_SETS",
    "Ack",
    "ErrorReply",
    "Job",
    "JobBatch",
    "JobRequest",
    "Result",
    "ResultBatch",
    "Status",
]

MAX_BATCH = 256
"""Most jobs or results in one message."""
Issued = Callable[[str], "tuple[str, ...] | None"]
"""Job id -> the program handed out for it (None when not known)."""
_BIG = 10**12
_FIT = 1e9
PRIMITIVE_SETS: dict[str, PrimitiveSet] = {"reaching": REACHING}


def _program(value: Any, where: str, task: str = "reaching") -> tuple[str, ...]:
    pset = PRIMITIVE_SETS.get(task)
    if pset is None:
        raise SchemaError(f"{where}: unknown task {task!r} (known: {', '.join(PRIMITIVE_SETS)})")
    if not isinstance(value, list) or len(value) > MAX_PROGRAM_TOKENS:
        raise SchemaError(f"{where}: program must be an array of at most "
                          f"{MAX_PROGRAM_TOKENS} primitive names")
    try:
        return Program.from_tokens(value, pset).tokens
    except SchemaError as exc:
        raise SchemaError(f"{where}: {exc.reason}") from None


@dataclass(frozen=True)
class JobRequest:
    """A worker asks for up to ``max_jobs`` jobs, and renews the leases it still holds."""

    TYPE: ClassVar[str] = "job_request"
    worker: str
    """Worker id (a name: letters, digits, '-', '_', '.')."""
    task: str = "reaching"
    """Task the worker's robot can do."""
    space: str = ""
    """Memo space of the worker's robot ('' when it has no memo)."""
    physical: bool = False
    """True when the robot is physical (its moves cost robot time)."""
    max_jobs: int = 1
    """How many new jobs the worker wants now, 0..256 (0: only renew)."""
    renew: tuple[str, ...] = ()
    """Job ids whose leases the worker still works on (heartbeat)."""
    release: tuple[str, ...] = ()
    """Job ids the worker could not evaluate (its robot failed): requeue them now (1.1)."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"worker": self.worker, "task": self.task, "space": self.space,
                                "physical": self.physical, "max_jobs": self.max_jobs,
                                "renew": list(self.renew), "release": list(self.release)})

    @classmethod
    def decode(cls, payload: bytes) -> JobRequest:
        f = unpack(payload, cls.TYPE)
        renew = _job_ids(f, "renew")
        release = _job_ids(f, "release")
        return cls(worker=f.str("worker", max_len=64, pattern=is_name),
                   task=f.str("task", max_len=32, default="reaching"),
                   space=f.str("space", max_len=128, default=""),
                   physical=f.bool("physical", default=False),
                   max_jobs=f.int("max_jobs", lo=0, hi=MAX_BATCH, default=1),
                   renew=tuple(renew), release=tuple(release))


def _job_ids(f: Fields, key: str) -> list[str]:
    ids = f.list(key, max_len=MAX_BATCH, default=[])
    if not all(isinstance(i, str) and len(i) <= 128 for i in ids):
        raise SchemaError(f"job_request: {key!r} must hold job ids (strings of at most 128)")
    return ids


@dataclass(frozen=True)
class Job:
    """One evaluation: run ``program`` once in the batch's world."""

    job_id: str
    """Unique id; results are idempotent by it."""
    program: tuple[str, ...]
    """Prefix tokens of the tree program."""

    @classmethod
    def _decode(cls, value: Any, where: str) -> Job:
        if type(value) is dict and len(value) == 2:  # the usual shape, checked inline
            job_id, program = value.get("job_id"), value.get("program")
            if (type(job_id) is str and len(job_id) <= 128 and type(program) is list
                    and len(program) <= MAX_PROGRAM_TOKENS):
                return cls(job_id, _program(program, f"{where}.program"))
        f = Fields(value, where)
        return cls(job_id=f.str("job_id", max_len=128), program=_program(f.list(
            "program", max_len=MAX_PROGRAM_TOKENS), f"{where}.program"))


@dataclass(frozen=True)
class JobBatch:
    """The coordinator's answer to a job request."""

    TYPE: ClassVar[str] = "job_batch"
    run: str
    """Run id."""
    task: str
    """Task of the jobs."""
    env: str
    """Environment name."""
    world: str
    """The environment file's text, so a worker needs no local copy."""
    budget: int
    """Step budget of each evaluation (motor commands)."""
    lease_s: float
    """Seconds until the leases of these jobs end unless renewed."""
    jobs: tuple[Job, ...] = ()
    """Leased jobs (may be empty)."""
    retry_s: float = 0.0
    """When empty and not done: wait this long before asking again, s."""
    done: bool = False
    """The run is over: stop asking."""

    def encode(self) -> bytes:
        # Built field by field: dataclasses.asdict would deep-copy every token of every job.
        return pack(self.TYPE, {
            "run": self.run, "task": self.task, "env": self.env, "world": self.world,
            "budget": self.budget, "lease_s": self.lease_s,
            "jobs": [{"job_id": j.job_id, "program": list(j.program)} for j in self.jobs],
            "retry_s": self.retry_s, "done": self.done})

    @classmethod
    def decode(cls, payload: bytes) -> JobBatch:
        f = unpack(payload, cls.TYPE)
        return cls(run=f.str("run", max_len=64, pattern=is_name),
                   task=f.str("task", max_len=32), env=f.str("env", max_len=64),
                   world=f.str("world", max_len=65536),
                   budget=f.int("budget", lo=1, hi=1_000_000),
                   lease_s=f.float("lease_s", lo=0.0, hi=86400.0),
                   jobs=tuple(f.each("jobs", max_len=MAX_BATCH, decode=Job._decode, default=[])),
                   retry_s=f.float("retry_s", lo=0.0, hi=3600.0, default=0.0),
                   done=f.bool("done", default=False))


@dataclass(frozen=True)
class Result:
    """The outcome of one job."""

    job_id: str
    """The job's id."""
    program: tuple[str, ...]
    """The program evaluated (echoed so a restarted coordinator can still use the result)."""
    fitness: float
    """Task fitness (reaching: equation 1 of seed 000)."""
    distance: float = 0.0
    """Final distance to the target, px."""
    moves: int = 0
    """Motor commands issued."""
    solved: bool = False
    """The task was achieved."""
    eval_s: float = 0.0
    """Wall time of the evaluation, s."""
    robot_s: float = 0.0
    """Robot time the evaluation cost, s (0 for the ideal simulator)."""

    @classmethod
    def _decode(cls, value: Any, where: str, issued: Issued | None = None) -> Result:
        fast = _plain_result(value, where, issued)
        if fast is not None:
            return fast
        f = Fields(value, where)
        return cls(job_id=f.str("job_id", max_len=128),
                   program=_program(f.list("program", max_len=MAX_PROGRAM_TOKENS),
                                    f"{where}.program"),
                   fitness=f.float("fitness", lo=-_FIT, hi=_FIT),
                   distance=f.float("distance", lo=0.0, hi=_FIT, default=0.0),
                   moves=f.int("moves", lo=0, hi=_BIG, default=0),
                   solved=f.bool("solved", default=False),
                   eval_s=f.float("eval_s", lo=0.0, hi=_FIT, default=0.0),
                   robot_s=f.float("robot_s", lo=0.0, hi=_FIT, default=0.0))

    def _body(self) -> dict[str, Any]:
        return {"job_id": self.job_id, "program": list(self.program), "fitness": self.fitness,
                "distance": self.distance, "moves": self.moves, "solved": self.solved,
                "eval_s": self.eval_s, "robot_s": self.robot_s}


def _plain_result(value: Any, where: str, issued: Issued | None = None) -> Result | None:
    """The result a well-formed map holds, checked inline (the per-field accessors cost more
    than the rest of the decoding); None sends anything unusual through the accessors, which
    accept the same and say what is wrong. A program equal to the one ``issued`` for the job
    is that one (valid when it was issued) and is not validated again."""
    if type(value) is not dict:
        return None
    get = value.get
    job_id, program, fitness = get("job_id"), get("program"), get("fitness")
    distance, moves, solved = get("distance", 0.0), get("moves", 0), get("solved", False)
    eval_s, robot_s = get("eval_s", 0.0), get("robot_s", 0.0)
    # Comparisons are False for NaN, so a chained range check also refuses it.
    if not (type(job_id) is str and len(job_id) <= 128 and type(program) is list
            and len(program) <= MAX_PROGRAM_TOKENS
            and type(fitness) is float and -_FIT <= fitness <= _FIT
            and type(distance) is float and 0.0 <= distance <= _FIT
            and type(moves) is int and 0 <= moves <= _BIG and type(solved) is bool
            and type(eval_s) is float and 0.0 <= eval_s <= _FIT
            and type(robot_s) is float and 0.0 <= robot_s <= _FIT):
        return None
    known = issued(job_id) if issued is not None else None
    if known is None or len(known) != len(program) or tuple(program) != known:
        known = _program(program, f"{where}.program")
    return Result(job_id, known, fitness, distance, moves, solved, eval_s, robot_s)


@dataclass(frozen=True)
class ResultBatch:
    """A worker hands results in; the reply is an :class:`Ack`."""

    TYPE: ClassVar[str] = "result_batch"
    worker: str
    """Worker id."""
    results: tuple[Result, ...]
    """Results (1..256)."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"worker": self.worker,
                                "results": [r._body() for r in self.results]})

    @classmethod
    def decode(cls, payload: bytes, issued: Issued | None = None) -> ResultBatch:
        """Decode and validate; ``issued(job_id)`` may give the program handed out for a job
        (None if unknown): a result that echoes it exactly skips a second validation."""
        f = unpack(payload, cls.TYPE)
        decode = Result._decode if issued is None else partial(Result._decode, issued=issued)
        results = f.each("results", max_len=MAX_BATCH, decode=decode)
        if not results:
            raise SchemaError("result_batch: 'results' is empty; send at least one result")
        return cls(worker=f.str("worker", max_len=64, pattern=is_name), results=tuple(results))


@dataclass(frozen=True)
class Ack:
    """The coordinator's acknowledgement: every job id sent is in exactly one list."""

    TYPE: ClassVar[str] = "ack"
    accepted: tuple[str, ...] = ()
    """Results inserted now."""
    duplicate: tuple[str, ...] = ()
    """Results already received before (ignored)."""
    late: tuple[str, ...] = ()
    """Results for unknown jobs or a finished run (recorded, not inserted)."""

    def encode(self) -> bytes:
        return pack(self.TYPE, {"accepted": list(self.accepted),
                                "duplicate": list(self.duplicate), "late": list(self.late)})

    @classmethod
    def decode(cls, payload: bytes) -> Ack:
        f = unpack(payload, cls.TYPE)

        def ids(key: str) -> tuple[str, ...]:
            values = f.list(key, max_len=MAX_BATCH, default=[])
            if not all(isinstance(v, str) for v in values):
                raise SchemaError(f"ack: {key!r} must hold job ids (strings)")
            return tuple(values)

        return cls(accepted=ids("accepted"), duplicate=ids("duplicate"), late=ids("late"))


@dataclass(frozen=True)
class Status:
    """A run's status, the reply of ``<prefix>/<run>/status``."""

    TYPE: ClassVar[str] = "status"
    run: str
    """Run id."""
    task: str
    """Task name."""
    env: str
    """Environment name."""
    state: str
    """'running' or 'done'."""
    seed: int
    """The run's seed."""
    evaluations: int
    """Results inserted so far."""
    generations: float
    """Generation-equivalents: evaluations / population size."""
    best_fitness: float
    """Best fitness so far (-1e9 before the first result)."""
    best_program: str
    """Text form of the best program ('' before the first result)."""
    solved: bool
    """The target fitness was reached."""
    population: int
    """Population size."""
    workers: int
    """Workers whose liveliness tokens are present."""
    leased: int
    """Jobs out on lease."""
    queued: int
    """Jobs waiting to be leased (requeued after a failure)."""
    requeued: int
    """Jobs taken back from dead or late workers so far."""
    duplicates: int
    """Duplicate results acknowledged and ignored."""
    late: int
    """Late results (unknown job or finished run)."""
    rejected: int
    """Malformed messages refused with an error reply."""
    wall_s: float
    """Seconds since the run (or its resume) started."""
    stop_reason: str = ""
    """Why the run ended: 'solved', 'stagnation', 'budget' ('' while running)."""

    def encode(self) -> bytes:
        return pack(self.TYPE, asdict(self))

    @classmethod
    def decode(cls, payload: bytes) -> Status:
        f = unpack(payload, cls.TYPE)
        state = f.str("state", max_len=16)
        if state not in ("running", "done"):
            raise SchemaError(f"status: field 'state' must be 'running' or 'done', got {state!r}")
        n = {k: f.int(k, lo=0, hi=_BIG) for k in (
            "evaluations", "population", "workers", "leased", "queued", "requeued",
            "duplicates", "late", "rejected")}
        return cls(run=f.str("run", max_len=64, pattern=is_name), task=f.str("task", max_len=32),
                   env=f.str("env", max_len=64), state=state,
                   seed=f.int("seed", lo=-(2**63), hi=2**64 - 1),
                   generations=f.float("generations", lo=0.0, hi=_FIT),
                   best_fitness=f.float("best_fitness", lo=-_FIT, hi=_FIT),
                   best_program=f.str("best_program", max_len=65536),
                   solved=f.bool("solved"), wall_s=f.float("wall_s", lo=0.0, hi=_FIT),
                   stop_reason=f.str("stop_reason", max_len=32, default=""), **n)


@dataclass(frozen=True)
class ErrorReply:
    """The payload of every error reply (zenoh ``reply_err``)."""

    TYPE: ClassVar[str] = "error"
    reason: str
    """What was wrong and how to fix it."""
    code: str = "bad_request"
    """'bad_request', 'version', 'unknown_run', 'unavailable', 'internal'."""
    details: dict[str, Any] = field(default_factory=dict)
    """Extra machine-readable context."""

    def encode(self) -> bytes:
        return pack(self.TYPE, asdict(self))

    @classmethod
    def decode(cls, payload: bytes) -> ErrorReply:
        f = unpack(payload, cls.TYPE)
        details = f.map("details", default={}).data
        return cls(reason=f.str("reason", max_len=4096), code=f.str("code", max_len=32,
                   default="bad_request"), details=details)
