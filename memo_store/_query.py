"""One request to the memo store as a zenoh query, with the outcome made definite."""

from __future__ import annotations

from typing import Any

import zenoh

from schemas import ErrorReply, SchemaError, TransportError

from ._errors import MemoRequestError, StoreUnavailableError

__all__ = ["request"]


def request(session: Any, key: str, payload: bytes, timeout_s: float) -> bytes:
    """Send ``payload`` to the queryable on ``key`` and return the reply's payload.

    Raises :class:`MemoRequestError` for an error reply and :class:`StoreUnavailableError`
    when nothing answered (no store running, or the timeout passed).
    """
    try:
        replies = session.get(key, payload=payload, timeout=timeout_s)
        for reply in replies:
            if reply.ok is not None:
                return bytes(reply.ok.payload.to_bytes())
            error = bytes(reply.err.payload.to_bytes())
            if error != _ZENOH_TIMEOUT:
                raise _refusal(error)
    except zenoh.ZError as exc:
        raise TransportError(f"zenoh query on {key} failed: {exc}") from exc
    raise StoreUnavailableError(f"no memo store answered on {key} within {timeout_s:g} s; "
                                "is `evofleet memo serve` running and connected to the same "
                                "router and prefix?")


_ZENOH_TIMEOUT = b"Timeout"
"""The error payload zenoh itself delivers when a query's timeout passes unanswered."""


def _refusal(payload: bytes) -> MemoRequestError:
    try:
        error = ErrorReply.decode(payload)
    except SchemaError as exc:
        return MemoRequestError("internal", f"unreadable error reply: {exc.reason}")
    return MemoRequestError(error.code, error.reason)
