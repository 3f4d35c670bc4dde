"""A secured fleet on loopback: TLS with client certificates, passwords and the router's ACL.

The router runs the shipped ``deploy/router/router.json5`` and every component the config of
its role, rendered by :func:`evofleet._certs.write_fleet` with certificates made for the test.
zenoh drops what the access-control list refuses without telling the sender, so a refusal is
observed as a put that never arrives or a query that gets no reply, next to the same action by
the role allowed to do it (which does arrive). The router's own session sits inside the trust
boundary (the ACL filters links, not the router's local session) and serves as the observer.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh")
pytest.importorskip("cryptography")

from evofleet import _cmd_memo  # noqa: E402 - after the skips
from evofleet._certs import (  # noqa: E402
    issue_certificate,
    make_authority,
    render_template,
    write_fleet,
)
from memo_store import (  # noqa: E402
    ROBOT_VERBS,
    SPACE_VERBS,
    MemoClient,
    MemoRequestError,
    MemoService,
    MemoStorage,
    ObserveAck,
    OpenSpace,
    SpaceSpec,
    StoreUnavailableError,
    request,
    wait_for_store,
)
from schemas import (  # noqa: E402
    TransportError,
    free_endpoint,
    open_session,
    pack,
    zenoh_config,
)

pytestmark = pytest.mark.integration

TEMPLATES = Path(__file__).resolve().parents[2] / "deploy" / "router"
RUN, OTHER_RUN = "run-a", "run-b"
USERS = ("coordinator", "memo", "monitor", "worker-1", "worker-2", "agent-arm1")


@dataclass(frozen=True)
class Fleet:
    """Rendered configs and credentials of the test fleet, and its router's endpoint."""

    configs: dict[str, Path]
    endpoint: str
    router: Any
    """The router's own session: the observer inside the trust boundary."""

    def connect(self, user: str) -> Any:
        return open_session("client", connect=[self.endpoint],
                            config_file=str(self.configs[user]))

    def open_variant(self, user: str, changes: dict[str, str]) -> Any:
        """Open ``user``'s config with ``changes`` (zenoh config path -> JSON5 value)."""
        config = zenoh_config("client", connect=[self.endpoint],
                              config_file=str(self.configs[user]))
        for path, value in changes.items():
            config.insert_json5(path, value)
        return zenoh.open(config)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    out = tmp_path_factory.mktemp("fleet")
    configs = write_fleet(out, TEMPLATES, RUN, ["127.0.0.1", "localhost"], USERS)
    endpoint = tls(free_endpoint())
    with open_session("router", listen=[endpoint], config_file=str(configs["router"])) as router:
        yield Fleet(configs, endpoint, router)


def tls(endpoint: str) -> str:
    return endpoint.replace("tcp/", "tls/", 1)


def answers(session: Any, key: str, payload: bytes | None = None,
            timeout: float = 1.0) -> list[bytes]:
    """Payloads of the ok replies to one get."""
    return [reply.ok.payload.to_bytes()
            for reply in session.get(key, payload=payload, timeout=timeout)
            if reply.ok is not None]


def serve(session: Any, key: str, answer: bytes) -> Any:
    """A queryable replying ``answer`` on the key it was asked (as the fleet's services do)."""
    return session.declare_queryable(key, lambda query: query.reply(query.key_expr, answer))


class Inbox:
    """Samples a subscriber received, for waiting on one or making sure one never came."""

    def __init__(self) -> None:
        self.keys: list[str] = []
        self._changed = threading.Condition()

    def __call__(self, sample: Any) -> None:
        with self._changed:
            self.keys.append(str(sample.key_expr))
            self._changed.notify_all()

    def wait_for(self, key: str, timeout: float = 3.0) -> bool:
        with self._changed:
            return self._changed.wait_for(lambda: key in self.keys, timeout)


def observe(session: Any, key: str = "evofleet/**") -> tuple[Inbox, Any]:
    inbox = Inbox()
    return inbox, session.declare_subscriber(key, inbox)


def wait_served(fleet: Fleet, *keys: str) -> None:
    """Wait until the router routes a query on each of ``keys`` to a queryable: fresh
    declarations reach it a moment after they are made."""
    for key in keys:
        wait_until(lambda key=key: bool(answers(fleet.router, key, timeout=0.5)),
                   f"a queryable on {key}")


def wait_delivered(publisher: Any, key: str, inbox: Inbox) -> None:
    """Put on ``key`` until ``inbox`` has it: a fresh subscription reaches the router a moment
    after it is made, and a put before that reaches no one."""
    wait_until(lambda: bool(publisher.put(key, b"new") or inbox.wait_for(key, timeout=0.1)),
               f"a put on {key} to arrive")


# ------------------------------------------------------------------ configs
@pytest.mark.parametrize("user", ["router", *USERS])
def test_every_rendered_config_loads(fleet: Fleet, user: str) -> None:
    settings = [line for line in fleet.configs[user].read_text().splitlines()
                if not line.lstrip().startswith("//")]
    assert not any(re.search(r"@[A-Z_]+@", line) for line in settings)
    config = zenoh.Config.from_file(str(fleet.configs[user]))
    assert "tls" in json.loads(config.get_json("transport/link/protocols"))
    assert json.loads(config.get_json("transport/link/tls/enable_mtls")) is True


def test_a_placeholder_without_a_value_is_an_error() -> None:
    with pytest.raises(ValueError, match="RUN"):
        render_template('{ key_exprs: ["evofleet/@RUN@/jobs"] }', {"CERTS": "/etc"})


# ------------------------------------------------------------------ authentication
def test_a_component_with_its_certificate_and_password_connects(fleet: Fleet) -> None:
    with fleet.connect("worker-1") as session:
        assert str(session.zid())
        assert any(str(fleet.router.zid()) == str(z) for z in session.info.routers_zid())


@pytest.mark.parametrize("changes", [
    pytest.param({"transport/auth/usrpwd": "{}", "transport/link/tls/enable_mtls": "false"},
                 id="no-credentials-at-all"),
    pytest.param({"transport/auth/usrpwd": "{}"}, id="certificate-but-no-password"),
    pytest.param({"transport/auth/usrpwd/password": '"not-the-password"'},
                 id="wrong-password"),
    pytest.param({"transport/auth/usrpwd/user": '"worker-9"'}, id="unknown-user"),
    pytest.param({"transport/link/tls/enable_mtls": "false"},
                 id="password-but-no-client-certificate"),
])
def test_a_client_without_valid_credentials_cannot_connect(fleet: Fleet,
                                                           changes: dict[str, str]) -> None:
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        fleet.open_variant("worker-1", changes)


def test_a_certificate_from_another_authority_is_refused(fleet: Fleet, tmp_path: Path) -> None:
    rogue = issue_certificate(make_authority(tmp_path, "rogue CA"), tmp_path, "worker-1")
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        fleet.open_variant("worker-1", {
            "transport/link/tls/connect_certificate": json.dumps(str(rogue.certificate)),
            "transport/link/tls/connect_private_key": json.dumps(str(rogue.private_key))})


def test_a_plain_tcp_client_cannot_connect(fleet: Fleet) -> None:
    plain = fleet.endpoint.replace("tls/", "tcp/", 1)
    with pytest.raises(TransportError):
        open_session("client", connect=[plain])


# ------------------------------------------------------------------ access control: workers
def test_a_worker_does_its_job_result_and_memo_queries(fleet: Fleet) -> None:
    """Every query a worker makes, memo verbs included: a new verb needs its ACL entry."""
    with ExitStack() as stack:
        coordinator, memo, worker = (stack.enter_context(fleet.connect(user))
                                     for user in ("coordinator", "memo", "worker-1"))
        for verb in ("jobs", "results", "status"):
            stack.enter_context(serve(coordinator, f"evofleet/{RUN}/{verb}", verb.encode()))
        serve_memo_verbs(stack, memo)
        tokens, watch = observe_liveliness(coordinator, f"evofleet/{RUN}/workers/*")
        stack.enter_context(watch)
        events, subscriber = observe(worker, "evofleet/memo/*/events")
        stack.enter_context(subscriber)
        memo_queries = memo_keys("arm3.A.ideal.sim", "sim-worker-1")
        wait_served(fleet, f"evofleet/{RUN}/jobs", f"evofleet/{RUN}/results",
                    *(key for key, _ in memo_queries))

        assert answers(worker, f"evofleet/{RUN}/jobs", b"request") == [b"jobs"]
        assert answers(worker, f"evofleet/{RUN}/results", b"results") == [b"results"]
        for key, verb in memo_queries:
            assert answers(worker, key) == [verb.encode()]
        wait_delivered(memo, "evofleet/memo/arm3.A.ideal.sim/events", events)
        stack.enter_context(worker.liveliness().declare_token(f"evofleet/{RUN}/workers/worker-1"))
        assert tokens.wait_for(f"evofleet/{RUN}/workers/worker-1")


def serve_memo_verbs(stack: ExitStack, memo: Any) -> None:
    """Stand-in memo queryables answering their verb, on the keys the store declares."""
    for verb in SPACE_VERBS:
        stack.enter_context(serve(memo, f"evofleet/memo/*/{verb}", verb.encode()))
    for verb in ROBOT_VERBS:
        stack.enter_context(serve(memo, f"evofleet/memo/*/{verb}/*", verb.encode()))


def memo_keys(space: str, robot: str) -> list[tuple[str, str]]:
    """(key, verb) of every memo query a worker whose robot is ``robot`` makes: observations
    go on the robot's own key, never on the key without a robot."""
    return [*((f"evofleet/memo/{space}/{verb}", verb) for verb in SPACE_VERBS
              if verb not in ROBOT_VERBS),
            *((f"evofleet/memo/{space}/{verb}/{robot}", verb) for verb in ROBOT_VERBS)]


def observe_liveliness(session: Any, key: str) -> tuple[Inbox, Any]:
    inbox = Inbox()
    return inbox, session.liveliness().declare_subscriber(key, inbox, history=True)


def test_a_worker_cannot_reach_another_runs_keys(fleet: Fleet) -> None:
    with ExitStack() as stack:
        worker = stack.enter_context(fleet.connect("worker-1"))
        # The router itself answers everything: only the ACL stands between it and the worker.
        stack.enter_context(serve(fleet.router, "evofleet/**", b"router"))

        assert answers(worker, f"evofleet/{RUN}/jobs") == [b"router"]  # the control
        assert answers(worker, f"evofleet/{OTHER_RUN}/jobs") == []
        assert answers(worker, f"evofleet/{OTHER_RUN}/results", b"results") == []
        assert answers(worker, "evofleet/*/jobs") == []  # workers must name their run
        stack.enter_context(worker.liveliness().declare_token(
            f"evofleet/{OTHER_RUN}/workers/worker-1"))
        stack.enter_context(worker.liveliness().declare_token(f"evofleet/{RUN}/workers/worker-1"))

        def alive() -> set[str]:
            return {str(reply.ok.key_expr) for reply in
                    fleet.router.liveliness().get("evofleet/**", timeout=1.0) if reply.ok}

        # the refused token was declared first: had it passed, it would be here by now
        wait_until(lambda: f"evofleet/{RUN}/workers/worker-1" in alive(), "the allowed token")
        assert alive() == {f"evofleet/{RUN}/workers/worker-1"}


def test_a_worker_cannot_publish_progress_or_serve_status(fleet: Fleet) -> None:
    with ExitStack() as stack:
        worker, monitor = (stack.enter_context(fleet.connect(user))
                           for user in ("worker-1", "monitor"))
        seen, subscriber = observe(fleet.router)  # the router's own: at once in place
        stack.enter_context(subscriber)
        stack.enter_context(serve(worker, f"evofleet/{RUN}/status", b"forged status"))
        stack.enter_context(serve(worker, "evofleet/memo/*/lookup", b"forged entries"))
        worker.put(f"evofleet/{RUN}/progress", b"forged progress")
        # Allowed and sent last: once it is in, all of the above has reached the router.
        worker.put("evofleet/agents/arm1/command", b"sentinel")
        assert seen.wait_for("evofleet/agents/arm1/command")
        assert f"evofleet/{RUN}/progress" not in seen.keys
        assert answers(monitor, f"evofleet/{RUN}/status") == []
        with fleet.connect("worker-2") as other_worker:
            assert answers(other_worker, "evofleet/memo/arm3.A.ideal.sim/lookup") == []


# ------------------------------------------------------------------ access control: the rest
def test_a_monitor_reads_status_and_memo_stats_only(fleet: Fleet) -> None:
    with ExitStack() as stack:
        coordinator, memo, monitor = (stack.enter_context(fleet.connect(user))
                                      for user in ("coordinator", "memo", "monitor"))
        for verb in ("jobs", "results", "status"):
            stack.enter_context(serve(coordinator, f"evofleet/{RUN}/{verb}", verb.encode()))
        stack.enter_context(serve(memo, "evofleet/memo/stats", b"stats"))
        stack.enter_context(serve(memo, "evofleet/memo/*/lookup", b"lookup"))
        seen, subscriber = observe(fleet.router)
        stack.enter_context(subscriber)
        wait_served(fleet, *(f"evofleet/{RUN}/{verb}" for verb in ("jobs", "results", "status")),
                    "evofleet/memo/stats", "evofleet/memo/arm3.A.ideal.sim/lookup")

        assert answers(monitor, f"evofleet/{RUN}/status") == [b"status"]
        assert answers(monitor, "evofleet/*/status") == [b"status"]
        assert answers(monitor, "evofleet/memo/stats") == [b"stats"]
        assert answers(monitor, f"evofleet/{RUN}/jobs", b"request") == []
        assert answers(monitor, f"evofleet/{RUN}/results", b"results") == []
        assert answers(monitor, "evofleet/memo/arm3.A.ideal.sim/lookup") == []
        monitor.put(f"evofleet/{RUN}/progress", b"forged progress")
        monitor.put("evofleet/memo/stats", b"forged stats")
        # A monitor may put nothing, so its marker is a query: sent after the puts on the same
        # link, it is answered only once the router has dealt with them.
        assert answers(monitor, f"evofleet/{RUN}/status") == [b"status"]
        assert seen.keys == []


def test_a_coordinator_cannot_serve_another_run(fleet: Fleet) -> None:
    with ExitStack() as stack:
        stray, own = (stack.enter_context(fleet.connect("coordinator")) for _ in range(2))
        seen, subscriber = observe(fleet.router)
        stack.enter_context(subscriber)
        stack.enter_context(serve(own, f"evofleet/{RUN}/status", b"own"))
        wait_served(fleet, f"evofleet/{RUN}/status")
        for verb in ("jobs", "results", "status"):
            stack.enter_context(serve(stray, f"evofleet/{OTHER_RUN}/{verb}", b"other"))
        stray.put(f"evofleet/{RUN}/progress", b"sentinel")  # allowed, sent last
        assert seen.wait_for(f"evofleet/{RUN}/progress")
        assert answers(fleet.router, "evofleet/*/status") == [b"own"]
        assert answers(fleet.router, f"evofleet/{OTHER_RUN}/jobs") == []
        assert answers(fleet.router, f"evofleet/{OTHER_RUN}/results") == []


def test_a_robot_agent_uses_its_own_keys_only(fleet: Fleet) -> None:
    with ExitStack() as stack:
        agent = stack.enter_context(fleet.connect("agent-arm1"))
        seen, subscriber = observe(fleet.router)  # the router's own: at once in place
        stack.enter_context(subscriber)

        agent.put("evofleet/agents/arm2/state", b"not mine")
        agent.put(f"evofleet/{RUN}/progress", b"not mine")
        agent.put("evofleet/memo/arm3.A.ideal.sim/events", b"not mine")
        agent.put("evofleet/agents/arm1/state", b"mine")  # sent last
        assert seen.wait_for("evofleet/agents/arm1/state")
        assert seen.keys == ["evofleet/agents/arm1/state"]
        assert answers(agent, f"evofleet/{RUN}/status") == []


def test_a_robot_agent_runs_the_worker_it_hosts(fleet: Fleet) -> None:
    """`evofleet agent --id arm1` is also worker arm1 with robot arm1, holding its driver
    token: jobs, results, the memo and liveliness, under its own id only."""
    with ExitStack() as stack:
        coordinator, memo, agent = (stack.enter_context(fleet.connect(user))
                                    for user in ("coordinator", "memo", "agent-arm1"))
        for verb in ("jobs", "results"):
            stack.enter_context(serve(coordinator, f"evofleet/{RUN}/{verb}", verb.encode()))
        serve_memo_verbs(stack, memo)
        tokens, watch = observe_liveliness(fleet.router, "evofleet/**")
        stack.enter_context(watch)
        events, subscriber = observe(agent, "evofleet/memo/*/events")
        stack.enter_context(subscriber)
        memo_queries = memo_keys("arm3.A.lab.phys", "arm1")
        wait_served(fleet, f"evofleet/{RUN}/jobs", f"evofleet/{RUN}/results",
                    *(key for key, _ in memo_queries))

        assert answers(agent, f"evofleet/{RUN}/jobs", b"request") == [b"jobs"]
        assert answers(agent, f"evofleet/{RUN}/results", b"results") == [b"results"]
        for key, verb in memo_queries:
            assert answers(agent, key) == [verb.encode()]
        wait_delivered(memo, "evofleet/memo/arm3.A.lab.phys/events", events)
        for key in (f"evofleet/{RUN}/workers/worker-1", f"evofleet/{OTHER_RUN}/workers/arm1",
                    f"evofleet/{RUN}/workers/arm1", "evofleet/agents/arm1/driver"):
            stack.enter_context(agent.liveliness().declare_token(key))
        assert tokens.wait_for("evofleet/agents/arm1/driver")
        assert tokens.wait_for(f"evofleet/{RUN}/workers/arm1")
        # the refused tokens were declared first: had they passed, they would be here
        assert set(tokens.keys) == {f"evofleet/{RUN}/workers/arm1", "evofleet/agents/arm1/driver"}
        assert answers(agent, f"evofleet/{OTHER_RUN}/jobs", b"request") == []
        # a second agent arm1 elsewhere sees the driver token, and refuses to start
        with fleet.connect("agent-arm1") as second:
            held = [r.ok for r in second.liveliness().get("evofleet/agents/arm1/driver",
                                                          timeout=1.0) if r.ok is not None]
            assert [str(sample.key_expr) for sample in held] == ["evofleet/agents/arm1/driver"]


def test_a_worker_drives_a_robot_agent(fleet: Fleet) -> None:
    with ExitStack() as stack:
        agent, worker = (stack.enter_context(fleet.connect(user))
                         for user in ("agent-arm1", "worker-1"))
        stack.enter_context(serve(agent, "evofleet/agents/arm1/move", b"moved"))
        states, subscriber = observe(worker, "evofleet/agents/arm1/state")
        stack.enter_context(subscriber)
        wait_served(fleet, "evofleet/agents/arm1/move")
        assert answers(worker, "evofleet/agents/arm1/move", b"command") == [b"moved"]
        wait_delivered(agent, "evofleet/agents/arm1/state", states)


# ------------------------------------------------------------------ the memo: who may write
SIM = SpaceSpec(name="arm3.A.ideal.sim", model="arm3", world="A", calibration="ideal",
                physical=False)
PHYS = SpaceSpec(name="arm3.A.lab.phys", model="arm3", world="A", calibration="lab",
                 physical=True)
PHYS_B = SpaceSpec(name="arm3.B.lab.phys", model="arm3", world="B", calibration="lab",
                   physical=True)
REGISTERED = ((PHYS, "arm1"), (PHYS, "arm2"), (SIM, "sim-worker-1"))
"""Who the operator registered: arm1 for PHYS only, not for PHYS_B; not sim-worker-2."""
ACL = "dropped by the ACL"
POINTS = [[160.0, 228.0], [160.0, 158.0], [160.0, 103.0], [160.0, 63.0]]


@pytest.fixture
def memo_store(fleet: Fleet, tmp_path: Path) -> Iterator[MemoStorage]:
    """The store as the memo user, requiring registration (as its systemd unit runs it), with
    its spaces declared and the robots of REGISTERED registered."""
    with fleet.connect("memo") as session, \
            closing(MemoStorage(tmp_path / "memo.db")) as storage, \
            MemoService(session, storage, require_registration=True):
        for spec, robot in REGISTERED:
            storage.registry.register(spec.name, robot, "operator@test")
        wait_for_store(fleet.router)  # its statistics, declared last, answer: all are in place
        for spec in (SIM, PHYS, PHYS_B):
            request(fleet.router, f"evofleet/memo/{spec.name}/open", OpenSpace(spec).encode(),
                    timeout_s=5.0)
        yield storage


def observe_key(space: SpaceSpec, robot: str | None) -> str:
    return f"evofleet/memo/{space.name}/observe" + (f"/{robot}" if robot else "")


def observe_message(space: SpaceSpec, robot: str) -> bytes:
    observation = {"obs_id": f"{robot}:1", "key": [30, 30, 30], "points": POINTS, "hit": False,
                   "see": True, "distance": 73.4, "robot": robot, "physical": space.physical,
                   "time": time.time()}
    return pack("memo_observe", {"space": space.name, "observations": [observation]})


def test_registered_robots_write_to_the_memo_on_their_own_keys(fleet: Fleet,
                                                              memo_store: MemoStorage) -> None:
    """The memo clients of the robot agent and of a worker, through the ACL."""
    for user, spec, robot in (("agent-arm1", PHYS, "arm1"), ("worker-1", SIM, "sim-worker-1")):
        with fleet.connect(user) as session, MemoClient(session, spec, timeout_s=2.0) as client:
            client.record(client.new_observation((30, 30, 30), POINTS, False, True, 73.4, robot,
                                                 physical=spec.physical))
            assert client.pending == 0
        stored = memo_store.observations_of(spec.name, (30, 30, 30))
        assert [o["robot"] for o in stored] == [robot]


@pytest.mark.parametrize("user, space, key_robot, robot, refusal, inside", [
    pytest.param("worker-2", SIM, "sim-worker-2", "sim-worker-2", "unregistered", None,
                 id="robot-not-registered"),
    pytest.param("agent-arm1", PHYS_B, "arm1", "arm1", "unregistered", None,
                 id="robot-registered-for-another-space-only"),
    pytest.param("agent-arm1", PHYS, "arm1", "arm2", "bad_request", None,
                 id="payload-names-another-robot-than-its-key"),
    pytest.param("worker-1", PHYS, "arm1", "arm1", ACL, "accepted",
                 id="worker-on-a-robot-agents-key"),
    pytest.param("agent-arm1", PHYS, "arm2", "arm2", ACL, "accepted",
                 id="robot-agent-on-another-robots-key"),
    pytest.param("worker-1", SIM, None, "sim-worker-1", ACL, "bad_request",
                 id="key-without-a-robot"),
    pytest.param("monitor", PHYS, "arm1", "arm1", ACL, "accepted",
                 id="monitor-on-a-robots-key"),
])
def test_observations_the_memo_refuses(fleet: Fleet, memo_store: MemoStorage, user: str,
                                       space: SpaceSpec, key_robot: str | None, robot: str,
                                       refusal: str, inside: str | None) -> None:
    """Each refusal stores nothing. The store's own refusals are error replies naming the
    robot and the space; the ACL's are silence, and ``inside`` is what the store answers the
    same request from inside the trust boundary (so the ACL alone stopped it)."""
    key, message = observe_key(space, key_robot), observe_message(space, robot)
    with fleet.connect(user) as session:
        if refusal == ACL:
            with pytest.raises(StoreUnavailableError):
                request(session, key, message, timeout_s=1.0)
        else:
            with pytest.raises(MemoRequestError) as refused:
                request(session, key, message, timeout_s=5.0)
            assert refused.value.code == refusal
            assert f"{robot!r}" in refused.value.reason and space.name in refused.value.reason
    assert memo_store.totals(space.name)[0].observations == 0
    if inside == "accepted":
        ack = ObserveAck.decode(request(fleet.router, key, message, timeout_s=5.0))
        assert ack.accepted == (f"{robot}:1",)
    elif inside is not None:
        with pytest.raises(MemoRequestError) as refused:
            request(fleet.router, key, message, timeout_s=5.0)
        assert refused.value.code == inside


# ------------------------------------------------------------------ routers and the CLI
def test_routers_of_one_fleet_forward_to_each_other(fleet: Fleet) -> None:
    edge_endpoint = tls(free_endpoint())
    with ExitStack() as stack:
        stack.enter_context(open_session("router", listen=[edge_endpoint],
                                         connect=[fleet.endpoint],
                                         config_file=str(fleet.configs["router"])))
        coordinator = stack.enter_context(fleet.connect("coordinator"))
        worker = stack.enter_context(open_session(
            "client", connect=[edge_endpoint], config_file=str(fleet.configs["worker-1"])))
        stack.enter_context(serve(coordinator, f"evofleet/{RUN}/jobs", b"jobs"))
        wait_until(lambda: answers(worker, f"evofleet/{RUN}/jobs") == [b"jobs"], "the edge")
        assert answers(worker, f"evofleet/{RUN}/status") == []  # the edge's ACL applies too


def wait_until(predicate: Callable[[], bool], what: str, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def test_cli_components_run_a_fleet_from_the_config_files(fleet: Fleet, tmp_path: Path) -> None:
    """`evofleet router` listens where its file says; the others take --zenoh-config. The
    worker evaluates through the memo, whose store requires registration (as its unit runs
    it): the operator registered the worker's robot beforehand."""
    endpoint = tls(free_endpoint())
    router_file = tmp_path / "router.json5"
    router_file.write_text(fleet.configs["router"].read_text()
                           .replace("tls/0.0.0.0:7447", endpoint))
    # The clients dial the router their files name.
    client_files = {user: tmp_path / f"{user}.json5"
                    for user in ("coordinator", "worker-1", "memo", "monitor")}
    for user, path in client_files.items():
        path.write_text(fleet.configs[user].read_text()
                        .replace("tls/127.0.0.1:7447", endpoint))
    started: list[subprocess.Popen[bytes]] = []

    def start(name: str, *argv: str) -> subprocess.Popen[bytes]:
        log = open(tmp_path / f"{name}.out", "wb")  # noqa: SIM115 - closed with the process
        process = subprocess.Popen([sys.executable, "-m", "evofleet.cli", *argv],
                                   stdout=log, stderr=subprocess.STDOUT,
                                   env={**os.environ, "PYTHONUNBUFFERED": "1"})
        started.append(process)
        return process

    db, space = str(tmp_path / "memo.sqlite"), "fleet.A.sim"
    assert _cmd_memo.main(["register", "--db", db, "--space", space,
                           "--robot", "sim-worker-1"]) == 0
    try:
        start("router", "router", "--zenoh-config", str(router_file))
        wait_until(lambda: "router listening" in (tmp_path / "router.out").read_text(),
                   "the router")
        coordinator = start("coordinator", "coordinator", "--zenoh-config",
                            str(client_files["coordinator"]), "--run", RUN, "--env", "A",
                            "--population", "20", "--max-evaluations", "40",
                            "--runs-dir", str(tmp_path / "runs"), "--json")
        start("worker", "worker", "--zenoh-config", str(client_files["worker-1"]),
              "--robot", "sim", "--run", RUN, "--id", "worker-1", "--memo", "--memo-space",
              space, "--journal-dir", str(tmp_path / "journals"))
        memo = start("memo", "memo", "serve", "--db", db, "--require-registration",
                     "--zenoh-config", str(client_files["memo"]))
        status = json.loads(_monitor(client_files["monitor"], coordinator, "status", "--json"))
        assert status["run"] == RUN
        stats = json.loads(_monitor(client_files["monitor"], memo, "memo", "stats", "--json"))
        assert isinstance(stats, dict)
        coordinator.wait(60)
        output = (tmp_path / "coordinator.out").read_text()
        assert coordinator.returncode == 0, output
        assert json.loads(output.strip().splitlines()[-1])["evaluations"] >= 40
        stats = json.loads(_monitor(client_files["monitor"], memo, "memo", "stats", "--json"))
        assert stats["spaces"][space]["observations"] > 0
    finally:
        for process in started:
            if process.poll() is None:
                process.kill()
                process.wait(10)


def _monitor(monitor_file: Path, server: subprocess.Popen[bytes], *command: str) -> str:
    """Output of an `evofleet` read command run as the monitor, retried until answered."""
    deadline = time.monotonic() + 30
    while True:
        done = subprocess.run([sys.executable, "-m", "evofleet.cli", *command,
                               "--zenoh-config", str(monitor_file), "--timeout", "1"],
                              capture_output=True, text=True, timeout=30)
        if done.returncode == 0:
            return done.stdout
        # 1: nobody answered yet, the server is still starting (`evofleet status` exits 2 on
        # a refused session; `memo stats` exits 1 on any failure, and times out here then)
        assert done.returncode == 1, done.stderr
        assert server.poll() is None and time.monotonic() < deadline, done.stderr
        time.sleep(0.2)
