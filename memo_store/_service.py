"""The memo store as a zenoh service: one queryable per request kind, each on its own thread.

Key expressions (``<p>`` is the deployment prefix, ``<space>`` a space name)::

    <p>/memo/<space>/open      query  memo_open      -> memo_space
    <p>/memo/<space>/lookup    query  memo_lookup    -> memo_entries
    <p>/memo/<space>/scan      query  memo_scan      -> memo_entries
    <p>/memo/<space>/observe   query  memo_observe   -> memo_observe_ack (after the commit)
    <p>/memo/<space>/report    query  memo_report    -> memo_report_ack
    <p>/memo/<space>/events    put    memo_event     (one per new observation)
    <p>/memo/stats             query  memo_stats_request -> memo_stats

Queries arrive through zenoh FIFO channels and are answered on worker threads, so a zenoh
callback never blocks; every query is dropped (``with query:``) right after its one reply,
or its sender would wait for its timeout. A request that does not validate gets an error reply
(:class:`schemas.ErrorReply`) with the reason and changes nothing.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from schemas import ErrorReply, Keys, ProtocolVersionError, SchemaError, TransportError

from ._errors import MemoRequestError
from ._messages import (
    Entries,
    Lookup,
    MemoEvent,
    Observe,
    ObserveAck,
    OpenSpace,
    Report,
    ReportAck,
    Scan,
    StatsReply,
    StatsRequest,
)
from ._stats import stats_body
from ._storage import MemoStorage

__all__ = ["SPACE_VERBS", "MemoService"]

SPACE_VERBS = ("open", "lookup", "scan", "observe", "report")
"""Queryables declared per space (``<p>/memo/*/<verb>``)."""
_CHANNEL = 256
log = logging.getLogger("memo_store")

Handler = Callable[[str, bytes], bytes]


class MemoService:
    """Serves one :class:`MemoStorage` on a zenoh session until :meth:`close`."""

    def __init__(self, session: Any, storage: MemoStorage, keys: Keys | None = None) -> None:
        self.session = session
        self.storage = storage
        self.keys = keys or Keys()
        self.refused = 0
        """Requests answered with an error reply so far."""
        self._queryables: list[Any] = []
        self._threads: list[threading.Thread] = []
        self._handlers: dict[str, Handler] = {
            "open": self._open, "lookup": self._lookup, "scan": self._scan,
            "observe": self._observe, "report": self._report, "stats": self._stats}

    def start(self) -> MemoService:
        routes = [(verb, self.keys.memo("*", verb)) for verb in SPACE_VERBS]
        routes.append(("stats", self.keys.memo_stats()))
        for verb, key in routes:
            try:
                queryable = self.session.declare_queryable(
                    key, zenoh.handlers.FifoChannel(_CHANNEL))
            except zenoh.ZError as exc:
                self.close()
                raise TransportError(f"cannot declare the memo queryable {key}: {exc}") from exc
            self._queryables.append(queryable)
            thread = threading.Thread(target=self._serve, args=(verb, queryable.handler),
                                      name=f"memo-{verb}", daemon=True)
            thread.start()
            self._threads.append(thread)
        log.info("memo store serving %s from %s (%d spaces)", self.keys.memo("*", "*"),
                 self.storage.path, len(self.storage.spaces()))
        return self

    def close(self) -> None:
        """Undeclare the queryables and wait for the threads to finish their query."""
        for queryable in self._queryables:
            # a closed session has undeclared everything already
            with contextlib.suppress(zenoh.ZError):
                queryable.undeclare()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._queryables.clear()
        self._threads.clear()

    def __enter__(self) -> MemoService:
        return self.start()

    def __exit__(self, *_: object) -> None:
        self.close()

    # the loop of each worker thread -------------------------------------------------------

    def _serve(self, verb: str, handler: Any) -> None:
        while True:
            try:
                query = handler.recv()
            except zenoh.ZError:
                return  # channel closed: the queryable was undeclared
            with query:
                self._answer(verb, query)

    def _answer(self, verb: str, query: Any) -> None:
        key = str(query.key_expr)
        space = key.rsplit("/", 2)[-2] if verb != "stats" else ""
        payload = bytes(query.payload.to_bytes()) if query.payload is not None else b""
        try:
            reply = self._handlers[verb](space, payload)
        except ProtocolVersionError as exc:
            self._refuse(query, key, exc.reason, "version")
        except SchemaError as exc:
            self._refuse(query, key, exc.reason, "bad_request")
        except MemoRequestError as exc:
            self._refuse(query, key, exc.reason, exc.code)
        except Exception as exc:  # a bug must not kill the thread: report it to the sender
            log.exception("memo store failed on %s", key)
            self._refuse(query, key, f"internal error: {exc}", "internal")
        else:
            query.reply(key, reply)

    def _refuse(self, query: Any, key: str, reason: str, code: str) -> None:
        self.refused += 1
        log.warning("refused %s (%s): %s", key, code, reason)
        query.reply_err(ErrorReply(reason=reason, code=code, details={"key": key}).encode())

    # one handler per request kind ---------------------------------------------------------

    def _open(self, space: str, payload: bytes) -> bytes:
        message = OpenSpace.decode(payload)
        _same_space(space, message.spec.name)
        return self.storage.open_space(message.spec).encode()

    def _lookup(self, space: str, payload: bytes) -> bytes:
        spec = self.storage.spec(space)
        message = Lookup.decode(payload, spec)
        _same_space(space, message.space)
        return Entries(space=space, entries=tuple(self.storage.lookup(space, message.keys))
                       ).encode()

    def _scan(self, space: str, payload: bytes) -> bytes:
        self.storage.spec(space)
        message = Scan.decode(payload)
        _same_space(space, message.space)
        entries, after = self.storage.scan(space, message.after, message.limit)
        return Entries(space=space, entries=tuple(entries), next=after).encode()

    def _observe(self, space: str, payload: bytes) -> bytes:
        spec = self.storage.spec(space)
        message = Observe.decode(payload, spec)
        _same_space(space, message.space)
        for obs in message.observations:
            if obs.physical != spec.physical:
                raise MemoRequestError("bad_request", f"observation {obs.obs_id} of robot "
                                       f"{obs.robot} is {_kind(obs.physical)} but space "
                                       f"{space!r} holds only {_kind(spec.physical)} "
                                       "observations; use a space of the robot's own kind")
        accepted, duplicate = self.storage.observe(space, message.observations)
        self._announce(space, accepted)
        return ObserveAck(accepted=tuple(o.obs_id for o, _ in accepted),
                          duplicate=tuple(duplicate)).encode()

    def _announce(self, space: str, accepted: list[Any]) -> None:
        key = self.keys.memo(space, "events")
        for obs, entry in accepted:
            try:
                self.session.put(key, MemoEvent(space=space, obs_id=obs.obs_id,
                                                robot=obs.robot, entry=entry).encode())
            except zenoh.ZError as exc:  # events are hints: clients read through on a miss
                log.warning("cannot publish on %s: %s", key, exc)

    def _report(self, space: str, payload: bytes) -> bytes:
        self.storage.spec(space)
        message = Report.decode(payload)
        _same_space(space, message.space)
        duplicate = self.storage.report(space, message.client, message.seq, message.counters)
        return ReportAck(client=message.client, seq=message.seq, duplicate=duplicate).encode()

    def _stats(self, _: str, payload: bytes) -> bytes:
        message = StatsRequest.decode(payload) if payload else StatsRequest()
        return StatsReply(body=stats_body(self.storage.totals(message.space))).encode()


def _same_space(key_space: str, message_space: str) -> None:
    if key_space != message_space:
        raise SchemaError(f"the message names space {message_space!r} but was sent to the key "
                          f"of space {key_space!r}; send it to <prefix>/memo/{message_space}/...")


def _kind(physical: bool) -> str:
    return "physical" if physical else "simulated"
