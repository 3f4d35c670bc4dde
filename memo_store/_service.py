"""The memo store as a zenoh service: one queryable per request kind, each on its own thread.

Key expressions (``<p>`` is the deployment prefix, ``<space>`` a space name)::

    <p>/memo/<space>/open      query  memo_open      -> memo_space
    <p>/memo/<space>/lookup    query  memo_lookup    -> memo_entries (memo_columns: 1.1)
    <p>/memo/<space>/scan      query  memo_scan      -> memo_entries (memo_columns: 1.1)
    <p>/memo/<space>/observe/<robot>
                               query  memo_observe   -> memo_observe_ack (after the commit)
    <p>/memo/<space>/observe   query  memo_observe   -> memo_observe_ack (no robot in the key)
    <p>/memo/<space>/report    query  memo_report    -> memo_report_ack
    <p>/memo/<space>/events    put    memo_event     (one per new observation)
    <p>/memo/stats             query  memo_stats_request -> memo_stats

Queries arrive through zenoh FIFO channels and are answered on worker threads, so a zenoh
callback never blocks; every query is dropped (``with query:``) right after its one reply,
or its sender would wait for its timeout. A request that does not validate gets an error reply
(:class:`schemas.ErrorReply`) with the reason and changes nothing.

Who may write: an observation sent on ``observe/<robot>`` must name that robot (the router's
ACL lets each component send on its own robot's key only); with ``require_registration`` the
robot must also be registered for the space (:mod:`memo_store._registry`) and the key without
a robot is refused. Without it (the default, ``evofleet up``) any robot may write.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from schemas import ErrorReply, Keys, ProtocolVersionError, SchemaError, TransportError, is_name

from ._columns import FlatLookup, decode_lookup, max_batch
from ._errors import MemoRequestError
from ._messages import (
    MAX_SCAN,
    Entries,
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

__all__ = ["ROBOT_VERBS", "SPACE_VERBS", "MemoService"]

SPACE_VERBS = ("open", "lookup", "scan", "observe", "report")
"""Queryables declared per space (``<p>/memo/*/<verb>``)."""
ROBOT_VERBS = ("observe",)
"""Queryables declared per space and robot (``<p>/memo/*/<verb>/*``): the key names the robot
whose observations the request carries, so that the router's ACL can bind it to one user."""
_OBSERVE_AS = "observe-as"
_CHANNEL = 256
log = logging.getLogger("memo_store")

Handler = Callable[[str, bytes], bytes]


class MemoService:
    """Serves one :class:`MemoStorage` on a zenoh session until :meth:`close`."""

    def __init__(self, session: Any, storage: MemoStorage, keys: Keys | None = None, *,
                 require_registration: bool = False) -> None:
        self.session = session
        self.storage = storage
        self.keys = keys or Keys()
        self.require_registration = require_registration
        """Refuse observations of robots not registered for their space (closed policy)."""
        self.refused = 0
        """Requests answered with an error reply so far."""
        self._queryables: list[Any] = []
        self._threads: list[threading.Thread] = []
        self._handlers: dict[str, Handler] = {
            "open": self._open, "lookup": self._lookup, "scan": self._scan,
            "observe": self._observe, "report": self._report, "stats": self._stats}

    def start(self) -> MemoService:
        routes = [(verb, self.keys.memo("*", verb)) for verb in SPACE_VERBS]
        routes.append((_OBSERVE_AS, self.keys.memo_observe("*", "*")))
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
        log.info("memo store serving %s from %s (%d spaces; %s)", self.keys.memo("*", "*"),
                 self.storage.path, len(self.storage.spaces()),
                 "registered robots only" if self.require_registration else "any robot")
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
        payload = bytes(query.payload.to_bytes()) if query.payload is not None else b""
        try:
            reply = self._handle(verb, key, payload)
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

    def _handle(self, verb: str, key: str, payload: bytes) -> bytes:
        if verb == _OBSERVE_AS:  # <p>/memo/<space>/observe/<robot>
            chunks = key.split("/")  # a wildcard query may have fewer chunks
            space, robot = (chunks[2], chunks[-1]) if len(chunks) == 5 else ("*", "")
            return self._observe(space, payload, robot)
        space = key.rsplit("/", 2)[-2] if verb != "stats" else ""
        return self._handlers[verb](space, payload)

    # one handler per request kind ---------------------------------------------------------

    def _open(self, space: str, payload: bytes) -> bytes:
        message = OpenSpace.decode(payload)
        _same_space(space, message.spec.name)
        return self.storage.open_space(message.spec).encode()

    def _lookup(self, space: str, payload: bytes) -> bytes:
        spec = self.storage.spec(space)
        message = decode_lookup(payload, spec)
        _same_space(space, message.space)
        if isinstance(message, FlatLookup):  # memo protocol 1.1: columns in, columns out
            return self.storage.lookup_columns(space, message.flat).encode()
        return Entries(space=space, entries=tuple(self.storage.lookup(space, message.keys))
                       ).encode()

    def _scan(self, space: str, payload: bytes) -> bytes:
        spec = self.storage.spec(space)
        message = Scan.decode(payload)
        _same_space(space, message.space)
        if message.columnar:
            limit = min(message.limit, max_batch(spec, MAX_SCAN))
            return self.storage.scan_columns(space, message.after, limit).encode()
        entries, after = self.storage.scan(space, message.after, message.limit)
        return Entries(space=space, entries=tuple(entries), next=after).encode()

    def _observe(self, space: str, payload: bytes, robot: str | None = None) -> bytes:
        spec = self.storage.spec(space)
        message = Observe.decode(payload, spec)
        _same_space(space, message.space)
        self._check_sender(space, robot, message.observations)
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

    def _check_sender(self, space: str, robot: str | None, observations: tuple[Any, ...]
                      ) -> None:
        """Every observation names the robot of its key, and that robot may write here."""
        own_key = self.keys.memo_observe(space, "<robot>")
        if robot is None:
            if self.require_registration:
                raise MemoRequestError("bad_request", "this store takes observations only from "
                                       f"registered robots, on the key naming the robot: send "
                                       f"them to {own_key}")
            return
        if not is_name(robot):
            raise SchemaError(f"{robot!r} in the observe key is not a robot name; send the "
                              f"observations to {own_key}")
        for obs in observations:
            if obs.robot != robot:
                theirs = self.keys.memo_observe(space, obs.robot)
                raise SchemaError(f"observation {obs.obs_id} names robot {obs.robot!r} but was "
                                  f"sent on the key of robot {robot!r}; a robot sends only its "
                                  f"own observations, each robot's to its own key ({theirs})")
        if self.require_registration and not self.storage.registry.is_registered(space, robot):
            raise MemoRequestError("unregistered", f"robot {robot!r} is not registered for space "
                                   f"{space!r}, nothing of the request was stored; an operator "
                                   f"registers it with `evofleet memo register --db "
                                   f"{self.storage.path} --space {space} --robot {robot}`")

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
