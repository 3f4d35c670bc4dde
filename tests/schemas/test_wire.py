"""The msgpack envelope: versions, typed field access, and bad bytes refused, never crashing."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas import (
    MAX_MESSAGE_BYTES,
    PROTOCOL_VERSION,
    Ack,
    ErrorReply,
    Fields,
    Job,
    JobBatch,
    JobRequest,
    ProtocolVersionError,
    Result,
    ResultBatch,
    SchemaError,
    Status,
    is_name,
    pack,
    unpack,
)

DECODERS: list[Callable[[bytes], Any]] = [
    JobRequest.decode, JobBatch.decode, ResultBatch.decode, Ack.decode, Status.decode,
    ErrorReply.decode,
]
MAJOR, MINOR = PROTOCOL_VERSION

SAMPLES: list[Any] = [
    JobRequest(worker="w-1", space="arm3-A-ideal", max_jobs=4, renew=("r1-0", "r1-1")),
    JobBatch(run="r1", task="reaching", env="A", world="format 1\n", budget=200, lease_s=30.0,
             jobs=(Job("r1-7", ("IF", "See", "Sp", "Sm")),)),
    ResultBatch(worker="w-1", results=(Result("r1-7", ("Sp",), 812.5, 187.5, 200),)),
    Ack(accepted=("r1-7",), duplicate=("r1-3",), late=("r0-1",)),
    Status(run="r1", task="reaching", env="A", state="running", seed=7, evaluations=10,
           generations=0.05, best_fitness=900.0, best_program="Sp", solved=False,
           population=200, workers=2, leased=3, queued=0, requeued=0, duplicates=0, late=0,
           rejected=0, wall_s=1.5),
    ErrorReply(reason="bad", code="version", details={"peer": [2, 0]}),
]


def raw(body: dict[str, Any]) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def envelope(message_type: str, version: Any = (MAJOR, MINOR), **body: Any) -> bytes:
    return raw({"v": list(version), "type": message_type, **body})


# --- envelope ----------------------------------------------------------------------------------


def test_pack_writes_the_version_and_type_and_unpack_reads_them() -> None:
    payload = pack("ack", {"accepted": ["a"]})
    decoded = msgpack.unpackb(payload)
    assert decoded == {"v": [MAJOR, MINOR], "type": "ack", "accepted": ["a"]}
    fields = unpack(payload, "ack")
    assert fields.list("accepted", max_len=4) == ["a"]


def test_unpack_accepts_any_of_several_expected_types() -> None:
    assert unpack(pack("status", {}), ("ack", "status")).str("type") == "status"
    with pytest.raises(SchemaError, match="'status' where ack or error was expected"):
        unpack(pack("status", {}), ("ack", "error"))


def test_unpack_takes_bytearray_and_memoryview() -> None:
    payload = pack("ack", {})
    assert unpack(bytearray(payload), "ack").str("type") == "ack"
    assert unpack(memoryview(payload), "ack").str("type") == "ack"


@pytest.mark.parametrize("decode", DECODERS)
@pytest.mark.parametrize("version", [(MAJOR + 1, 0), (MAJOR - 1, 9), (MAJOR + 10, MINOR)])
def test_another_major_version_is_refused(decode: Callable[[bytes], Any],
                                          version: tuple[int, int]) -> None:
    sample = next(s for s in SAMPLES if s.decode == decode)
    body = msgpack.unpackb(sample.encode())
    body["v"] = list(version)
    with pytest.raises(ProtocolVersionError, match="upgrade the older peer"):
        decode(raw(body))


@pytest.mark.parametrize("decode", DECODERS)
def test_a_newer_minor_version_with_unknown_fields_is_accepted(
        decode: Callable[[bytes], Any]) -> None:
    sample = next(s for s in SAMPLES if s.decode == decode)
    body = msgpack.unpackb(sample.encode())
    body["v"] = [MAJOR, MINOR + 3]
    body["field_of_the_future"] = {"anything": [1, 2.5, "x"]}
    assert decode(raw(body)) == sample


@pytest.mark.parametrize("version", [None, "1.0", [1], [1, 0, 0], [1.0, 0], [True, 0],
                                     ["1", "0"], {"major": 1}])
def test_a_missing_or_malformed_version_is_refused(version: Any) -> None:
    body: dict[str, Any] = {"type": "ack"}
    if version is not None:
        body["v"] = version
    with pytest.raises(ProtocolVersionError, match=r"expected \[major, minor\]"):
        Ack.decode(raw(body))


def test_the_version_is_checked_before_the_type() -> None:
    with pytest.raises(ProtocolVersionError):
        Ack.decode(envelope("a_message_from_the_future", version=(MAJOR + 1, 0)))


@pytest.mark.parametrize("decode", DECODERS)
def test_a_message_of_another_type_is_refused(decode: Callable[[bytes], Any]) -> None:
    for sample in SAMPLES:
        if sample.decode == decode:
            continue
        with pytest.raises(SchemaError, match="was expected"):
            decode(sample.encode())


@pytest.mark.parametrize("type_field", [None, 5, b"ack", ["ack"], "x" * 65])
def test_a_missing_or_bad_type_field_is_refused(type_field: Any) -> None:
    body: dict[str, Any] = {"v": [MAJOR, MINOR]}
    if type_field is not None:
        body["type"] = type_field
    with pytest.raises(SchemaError, match="'type'"):
        Ack.decode(raw(body))


# --- bytes that are not a message --------------------------------------------------------------


@pytest.mark.parametrize("decode", DECODERS)
def test_an_empty_payload_is_refused(decode: Callable[[bytes], Any]) -> None:
    with pytest.raises(SchemaError, match="empty payload"):
        decode(b"")


@pytest.mark.parametrize("decode", DECODERS)
@pytest.mark.parametrize("value", [[1, 2], 5, -1, 2.5, "ack", b"ack", None, True,
                                   msgpack.ExtType(3, b"x")])
def test_a_payload_that_is_not_a_map_is_refused(decode: Callable[[bytes], Any],
                                                value: Any) -> None:
    with pytest.raises(SchemaError, match="must be a msgpack map"):
        decode(msgpack.packb(value, use_bin_type=True))


@pytest.mark.parametrize("payload", ["text", None, 5, ["list"]])
def test_a_payload_that_is_not_bytes_is_refused(payload: Any) -> None:
    with pytest.raises(SchemaError, match="payload must be bytes"):
        Ack.decode(payload)


@pytest.mark.parametrize("payload", [
    b"\xc1",                                   # never used in msgpack
    b"\x82\xa1v\x92\x01\x00",                  # a map of two entries holding one
    b"\xdd\xff\xff\xff\xff",                   # an array claiming 4 billion items
    b"\xdb\xff\xff\xff\xff",                   # a string claiming 4 GiB
    b"\xd6\xff\x00",                           # a broken timestamp
    pack("ack", {}) + b"\x00",                 # a valid message and trailing bytes
], ids=["reserved", "short map", "huge array", "huge string", "bad timestamp", "extra data"])
def test_invalid_msgpack_is_refused(payload: bytes) -> None:
    with pytest.raises(SchemaError, match="not valid msgpack") as caught:
        Ack.decode(payload)
    assert caught.value.reason.split("msgpack: ", 1)[1], "the reason names the fault"


def test_non_string_map_keys_are_refused() -> None:
    with pytest.raises(SchemaError, match="not valid msgpack"):
        Ack.decode(msgpack.packb({"v": [MAJOR, MINOR], "type": "ack", 1: "x"}))


def test_deep_nesting_is_refused() -> None:
    nested: Any = 1
    for _ in range(40):
        nested = [nested]
    with pytest.raises(SchemaError, match="nested deeper"):
        ErrorReply.decode(envelope("error", reason="r", details={"x": nested}))
    # msgpack itself gives up long before the interpreter would
    with pytest.raises(SchemaError):
        ErrorReply.decode(b"\x81\xa1v" + b"\x91" * 100_000 + b"\x00")


def test_shallow_nesting_is_accepted() -> None:
    details = {"a": [[{"b": [1, 2]}]]}
    assert ErrorReply.decode(envelope("error", reason="r", details=details)).details == details


def test_a_payload_over_the_size_limit_is_refused() -> None:
    payload = envelope("error", reason="r", details={"pad": "x" * MAX_MESSAGE_BYTES})
    assert len(payload) > MAX_MESSAGE_BYTES
    with pytest.raises(SchemaError, match="exceeds the limit"):
        ErrorReply.decode(payload)


def _decodes_or_refuses(decode: Callable[[bytes], Any], payload: bytes) -> bool:
    """True when ``payload`` decoded; False when refused with SchemaError; anything else fails."""
    try:
        decode(payload)
    except SchemaError as exc:
        assert exc.reason
        return False
    return True


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=256))
def test_random_bytes_decode_or_are_refused_with_a_schema_error(payload: bytes) -> None:
    for decode in DECODERS:
        _decodes_or_refuses(decode, payload)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(SAMPLES), st.data())
def test_truncated_messages_are_refused(sample: Any, data: st.DataObject) -> None:
    payload = sample.encode()
    cut = data.draw(st.integers(0, len(payload) - 1))
    for decode in DECODERS:
        assert not _decodes_or_refuses(decode, payload[:cut])


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(SAMPLES), st.data())
def test_corrupted_messages_decode_or_are_refused(sample: Any, data: st.DataObject) -> None:
    payload = bytearray(sample.encode())
    for _ in range(data.draw(st.integers(1, 4))):
        payload[data.draw(st.integers(0, len(payload) - 1))] = data.draw(st.integers(0, 255))
    for decode in DECODERS:
        _decodes_or_refuses(decode, bytes(payload))


_MSGPACK_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
    | st.text(max_size=8) | st.binary(max_size=8),
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=20,
)


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(SAMPLES), st.data(), _MSGPACK_VALUES)
def test_any_value_in_any_field_decodes_or_is_refused(sample: Any, data: st.DataObject,
                                                      value: Any) -> None:
    body = msgpack.unpackb(sample.encode())
    field = data.draw(st.sampled_from([k for k in body if k != "v"]) | st.text(max_size=8))
    _decodes_or_refuses(type(sample).decode, raw({**body, field: value}))


# --- typed field access ------------------------------------------------------------------------


def test_fields_require_a_map() -> None:
    with pytest.raises(SchemaError, match="job must be a map, got list"):
        Fields([1], "job")


def test_fields_give_values_and_defaults() -> None:
    f = Fields({"s": "name", "i": 3, "x": 2, "b": False, "l": [1], "m": {"k": 1}}, "msg")
    assert f.str("s", max_len=8) == "name"
    assert f.str("absent", default="d") == "d"
    assert f.int("i", lo=0, hi=3) == 3
    assert f.float("x", lo=0.0, hi=2.0) == 2.0
    assert isinstance(f.float("x", lo=0.0, hi=2.0), float)
    assert f.bool("b") is False
    assert f.list("l", max_len=1) == [1]
    assert f.map("m").int("k", lo=0, hi=1) == 1
    assert f.map("absent", default={}).data == {}


@pytest.mark.parametrize(("call", "match"), [
    (lambda f: f.str("missing"), "msg: missing field 'missing'"),
    (lambda f: f.str("i"), "'i' must be a string"),
    (lambda f: f.str("s", max_len=3), "at most 3 characters"),
    (lambda f: f.str("n", pattern=is_name), "a name of letters"),
    (lambda f: f.int("s", lo=0, hi=9), "an integer in"),
    (lambda f: f.int("i", lo=4, hi=9), r"an integer in \[4, 9\]"),
    (lambda f: f.int("x", lo=0, hi=9), "an integer in"),
    (lambda f: f.int("t", lo=0, hi=9), "an integer in"),
    (lambda f: f.float("nan", lo=-1.0, hi=1.0), "a finite number"),
    (lambda f: f.float("inf", lo=-1e300, hi=1e300), "a finite number"),
    (lambda f: f.float("ninf", lo=-1e300, hi=1e300), "a finite number"),
    (lambda f: f.float("x", lo=0.0, hi=1.0), r"in \[0.0, 1.0\]"),
    (lambda f: f.float("t", lo=0.0, hi=1.0), "a finite number"),
    (lambda f: f.float("s", lo=0.0, hi=1.0), "a finite number"),
    (lambda f: f.bool("i"), "true or false"),
    (lambda f: f.list("s", max_len=9), "an array"),
    (lambda f: f.list("l", max_len=2), "at most 2 items"),
    (lambda f: f.map("l"), "msg.l must be a map"),
    (lambda f: f.each("l", max_len=9, decode=lambda v, w: Fields(v, w)), r"msg.l\[0\]"),
])
def test_fields_refuse_wrong_types_and_ranges(call: Callable[[Fields], Any], match: str) -> None:
    fields = Fields({"s": "name", "n": "a/b", "i": 3, "x": 2.5, "t": True, "nan": float("nan"),
                     "inf": float("inf"), "ninf": float("-inf"), "l": [1, 2, 3]}, "msg")
    with pytest.raises(SchemaError, match=match):
        call(fields)


def test_long_values_are_shortened_in_reasons() -> None:
    with pytest.raises(SchemaError) as caught:
        Fields({"s": 7 * 10**80}, "msg").str("s")
    assert len(caught.value.reason) < 160
    assert "..." in caught.value.reason


@pytest.mark.parametrize("name", ["w", "worker-1", "arm3_A.ideal", "R2D2", "x" * 64])
def test_names_of_letters_digits_and_punctuation_are_names(name: str) -> None:
    assert is_name(name)


@pytest.mark.parametrize("name", ["", "x" * 65, "a/b", "a*", "a b", "run$", "wörker", "a\n",
                                  "**", "a?b", "é"])
def test_anything_else_is_not_a_name(name: str) -> None:
    assert not is_name(name)
