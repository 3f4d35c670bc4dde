"""The msgpack envelope every message travels in, and the validators decoders are built from.

Every payload is a msgpack map with at least ``"v": [major, minor]`` (the protocol version)
and ``"type": "<message type>"``. A peer of another major version is refused with
:class:`ProtocolVersionError`; a newer minor version is accepted (unknown keys are ignored).
"""

from __future__ import annotations

import builtins
import math
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import msgpack

from ._errors import ProtocolVersionError, SchemaError

__all__ = [
    "MAX_MESSAGE_BYTES",
    "PROTOCOL_VERSION",
    "Fields",
    "pack",
    "unpack",
]

PROTOCOL_VERSION = (1, 1)
"""(major, minor) of the wire protocol spoken by this version (1.1 added job release)."""
MAX_MESSAGE_BYTES = 4 * 1024 * 1024
"""Largest payload any decoder accepts, bytes."""
_MAX_NESTING = 16

T = TypeVar("T")


def pack(message_type: str, body: Mapping[str, Any]) -> bytes:
    """Encode ``body`` as a message of ``message_type`` with the protocol version."""
    data = {"v": list(PROTOCOL_VERSION), "type": message_type, **body}
    return msgpack.packb(data, use_bin_type=True)


def unpack(payload: bytes | bytearray | memoryview, expected: str | tuple[str, ...]) -> Fields:
    """Decode and check the envelope; returns the fields for the message decoder."""
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise SchemaError(f"payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_MESSAGE_BYTES:
        raise SchemaError(f"payload of {len(payload)} bytes exceeds the limit "
                          f"{MAX_MESSAGE_BYTES}")
    if not payload:
        raise SchemaError("empty payload: expected a msgpack map")
    try:
        data = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except (ValueError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError,
            TypeError, RecursionError) as exc:
        detail = str(exc) or type(exc).__name__  # some msgpack errors carry no message
        raise SchemaError(f"payload is not valid msgpack: {detail}") from None
    if not isinstance(data, dict):
        raise SchemaError(f"message must be a msgpack map, got {type(data).__name__}")
    _check_nesting(data, 0)
    fields = Fields(data, "message")
    _check_version(data)
    kinds = (expected,) if isinstance(expected, str) else expected
    kind = fields.str("type", max_len=64)
    if kind not in kinds:
        raise SchemaError(f"message type {kind!r} where {' or '.join(kinds)} was expected")
    return fields


def _check_version(data: dict[str, Any]) -> None:
    version = data.get("v")
    if (not isinstance(version, list) or len(version) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in version)):
        raise ProtocolVersionError("missing or malformed protocol version 'v' "
                                   f"(expected [major, minor], this peer speaks "
                                   f"{list(PROTOCOL_VERSION)})")
    if version[0] != PROTOCOL_VERSION[0]:
        raise ProtocolVersionError(f"protocol version {version[0]}.{version[1]} is not "
                                   f"compatible with {PROTOCOL_VERSION[0]}.{PROTOCOL_VERSION[1]}"
                                   "; upgrade the older peer")


def _check_nesting(value: Any, depth: int) -> None:
    if depth > _MAX_NESTING:
        raise SchemaError(f"message nested deeper than {_MAX_NESTING} levels")
    if isinstance(value, dict):
        children: Any = value.values()
    elif isinstance(value, list):
        children = value
    else:
        return
    if depth == _MAX_NESTING and children:  # its items would be one level too deep
        raise SchemaError(f"message nested deeper than {_MAX_NESTING} levels")
    # Only containers are walked: a program is one array of strings, not one call per token.
    kinds = set(map(type, children))
    if dict in kinds or list in kinds:
        for item in children:
            if type(item) is dict or type(item) is list:
                _check_nesting(item, depth + 1)


class Fields:
    """Typed, range-checked access to a decoded map; every failure is a SchemaError.

    The accessors are named after the types they return, so inside this class the builtin
    types are spelled ``builtins.str`` and so on.
    """

    def __init__(self, data: Any, where: builtins.str) -> None:
        if not isinstance(data, dict):
            raise SchemaError(f"{where} must be a map, got {type(data).__name__}")
        self.data: dict[str, Any] = data
        self.where = where

    def _get(self, key: builtins.str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            raise SchemaError(f"{self.where}: missing field {key!r}")
        return default

    def _fail(self, key: builtins.str, what: builtins.str, value: Any) -> SchemaError:
        shown = repr(value)
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        return SchemaError(f"{self.where}: field {key!r} must be {what}, got {shown}")

    def str(self, key: builtins.str, *, max_len: builtins.int = 256, default: Any = None,
            pattern: Callable[[builtins.str], builtins.bool] | None = None) -> builtins.str:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, str) or len(value) > max_len:
            raise self._fail(key, f"a string of at most {max_len} characters", value)
        if pattern is not None and not pattern(value):
            raise self._fail(key, "a name of letters, digits, '-', '_' or '.'", value)
        return value

    def int(self, key: builtins.str, *, lo: builtins.int, hi: builtins.int,
            default: Any = None) -> builtins.int:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
            raise self._fail(key, f"an integer in [{lo}, {hi}]", value)
        return value

    def float(self, key: builtins.str, *, lo: builtins.float, hi: builtins.float,
              default: Any = None) -> builtins.float:
        value = self._get(key, _REQUIRED if default is None else default)
        if (not isinstance(value, (int, float)) or isinstance(value, bool)
                or not math.isfinite(value) or not lo <= value <= hi):
            raise self._fail(key, f"a finite number in [{lo}, {hi}]", value)
        return float(value)

    def bool(self, key: builtins.str, *, default: Any = None) -> builtins.bool:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, bool):
            raise self._fail(key, "true or false", value)
        return value

    def list(self, key: builtins.str, *, max_len: builtins.int,
             default: Any = None) -> builtins.list[Any]:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, list) or len(value) > max_len:
            raise self._fail(key, f"an array of at most {max_len} items", value)
        return value

    def map(self, key: builtins.str, *, default: Any = None) -> Fields:
        value = self._get(key, _REQUIRED if default is None else default)
        return Fields(value, f"{self.where}.{key}")

    def each(self, key: builtins.str, *, max_len: builtins.int,
             decode: Callable[[Any, builtins.str], T],
             default: Any = None) -> builtins.list[T]:
        """Decode every item of an array with ``decode(item, where)``."""
        return [decode(item, f"{self.where}.{key}[{i}]")
                for i, item in enumerate(self.list(key, max_len=max_len, default=default))]


_REQUIRED = object()


def is_name(value: str) -> bool:
    """Names used in key expressions: 1..64 of letters, digits, '-', '_', '.'."""
    return 0 < len(value) <= 64 and all(c.isalnum() or c in "-_." for c in value) \
        and value.isascii()
