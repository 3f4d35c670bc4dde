"""``evofleet up``: a whole local fleet (router, coordinator, N workers) on one machine.

The router (a zenoh session in router mode listening on ``--listen``) and the coordinator run
in this process; the workers (and, with ``--online``, the memo store) are children, each a fresh
interpreter (zenoh sessions are not fork-safe), all started at once. Each logs to
``<run_dir>/logs/``, and only the processes started here are ended, by their own handles.
The run ends as soon as it is decided and every worker has been told; the summary is printed
before the fitness curve is drawn.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from ._children import Children, child_names
from ._cmd_fleet import add_experiment_options, best_text, run_config_from
from ._common import ENDPOINT_HELP, default_endpoint, install_stop_handlers, setup_logging

__all__ = ["register_up"]

SIM_BATCH = 32
"""Jobs per request of a simulated worker by default."""
ONLINE_BATCH = 8
"""Jobs per request of a worker with --online (robot time per evaluation) by default."""


def register_up(subparsers: Any) -> None:
    p = subparsers.add_parser("up", help="run a local fleet to the end of one experiment")
    add_experiment_options(p)
    p.add_argument("--workers", type=int, default=2, help="simulated workers (default 2)")
    p.add_argument("--listen", default=None,
                   help=f"router endpoint (default {ENDPOINT_HELP}; 'auto' picks a free port)")
    p.add_argument("--batch", type=int,
                   help=f"jobs per worker request (default {SIM_BATCH}; {ONLINE_BATCH} with "
                   "--online): a simulated evaluation takes a fraction of a millisecond, so "
                   "bigger batches spread the messages over more of them")
    p.add_argument("--online", action="store_true",
                   help="evaluate through a memo store started with the fleet, the simulated "
                   "arm treated as a physical robot (every physical or sync move costs robot "
                   "time); the summary gains a 'memo' object")
    p.add_argument("--move-s", type=float, default=1.0,
                   help="with --online: robot time of one physical or sync move, s (default 1)")
    p.add_argument("--memo-entry", choices=["step", "line"], default="step",
                   help="with --online: how a miss's physical move enters the unknown "
                   "configuration (see `evofleet worker --help`)")
    p.add_argument("--memo-per-worker", action="store_true",
                   help="with --online: each worker its own memo space (named after the "
                   "worker) instead of one shared by all, to measure what sharing buys")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line last")
    p.add_argument("--quiet", action="store_true", help="no live progress line")
    p.add_argument("--no-plot", action="store_true",
                   help="do not draw fitness_curve.png (the CSV is still written)")
    p.add_argument("--prefix", default="evofleet",
                   help="key expression prefix (default evofleet)")
    p.set_defaults(func=cmd_up)


def _port_free(endpoint: str) -> bool:
    """Nothing listens on ``endpoint``'s port. Connections of a fleet that just ended linger
    there in TIME_WAIT for a minute; they do not keep a router from listening (it binds with
    SO_REUSEADDR, as this check does), so they do not count."""
    import socket

    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    with socket.socket() as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, int(port)))
        except OSError:
            return False
    return True


def _checked_run(args: argparse.Namespace) -> Any:
    """The run's configuration, its environment found: checked before any process starts."""
    from robot_agents import load_world

    config = run_config_from(args)
    load_world(config.env)
    if args.workers < 1:
        raise ValueError(f"--workers is {args.workers}: a fleet needs at least one worker")
    return config


def cmd_up(args: argparse.Namespace) -> int:
    from coordinator import CoordinatorError
    from robot_agents import RobotError
    from schemas import free_endpoint

    listen = args.listen or default_endpoint()
    endpoint = free_endpoint() if listen == "auto" else listen
    if not endpoint.startswith("tcp/"):
        print("evofleet up: --listen must be a tcp/HOST:PORT endpoint", file=sys.stderr)
        return 2
    if not _port_free(endpoint):
        print(f"evofleet up: {endpoint} is in use (another fleet?); pass --listen auto or "
              "another port", file=sys.stderr)
        return 2
    try:
        config = _checked_run(args)
    except (RobotError, CoordinatorError, ValueError, OSError) as exc:
        print(f"evofleet up: {exc}", file=sys.stderr)
        return 2
    fleet = Children()
    try:
        for name in child_names(args.workers, args.online):
            fleet.spawn(name)
        if config.dispatch.reuse_outcomes is None:  # simulated workers are deterministic
            config = replace(config, dispatch=replace(config.dispatch,
                                                      reuse_outcomes=not args.online))
        run_dir = args.runs_dir / config.run
        run_dir.mkdir(parents=True, exist_ok=True)
        setup_logging(0, run_dir / "logs" / "coordinator.log")
        outcome = _run_fleet(fleet, args, config, run_dir, endpoint)
    finally:
        fleet.stop()
    if outcome is None:
        print("evofleet up: interrupted; continue with `evofleet coordinator --resume "
              f"{run_dir}` and workers", file=sys.stderr)
        return 130
    summary, history = outcome
    if not args.no_plot:
        from coordinator import write_fitness_curve

        write_fitness_curve(run_dir / "fitness_curve.png", history, config.gp.population,
                            summary)
    return 0 if summary.get("evaluations", 0) > 0 else 1


def _run_fleet(fleet: Children, args: argparse.Namespace, config: Any, run_dir: Path,
               endpoint: str) -> tuple[dict[str, Any], list[Any]] | None:
    """Router and coordinator in this process, memo store and workers as children.

    Everything starts at once: the children were spawned before the run was configured, the
    router session listens before any of them is told its command line, and a worker that
    asks before the coordinator serves simply asks again. The summary is printed
    as soon as the run is over (before the children have exited and the curve is drawn).
    """
    (run_dir / "run_options.json").write_text(json.dumps({"workers": args.workers,
                                                          "endpoint": endpoint}) + "\n")
    with _router_session(endpoint) as session:
        memo_argv = _start_children(fleet, args, config, run_dir, endpoint)
        from coordinator import CoordinatorService
        from schemas import Keys

        if args.online:
            _wait_for_memo(session, args.prefix)
        service = CoordinatorService(session, config, run_dir, keys=Keys(args.prefix),
                                     curve=False)
        interrupted = install_stop_handlers(service.stop)
        workers_failed = _Watch(fleet, service)
        progress = _Progress(enabled=not args.quiet)
        summary = service.run(on_progress=progress.show)
        progress.close()
        workers_failed.stop()
        if workers_failed.fired:
            print(f"\nevofleet up: every worker has exited and some failed; see "
                  f"{run_dir / 'logs'}; continue with `evofleet coordinator --resume "
                  f"{run_dir}`", file=sys.stderr)
        if interrupted.is_set() or workers_failed.fired:
            _let_workers_leave(fleet, set())  # none was told: the run did not end
            return None
        if memo_argv:
            _let_workers_leave(fleet, service.told_done, timeout=30.0)  # counts come at exit
            summary["memo"] = _memo_summary(session, args.prefix)
            (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        _print(summary, args.json)
        _let_workers_leave(fleet, service.told_done)
        return summary, list(service.strategy.best_history)


def _router_session(endpoint: str) -> Any:
    """A zenoh session in router mode listening on ``endpoint``: the fleet's router.

    Scouting is off, so its delay (0.5 s by default, spent inside ``open``) buys nothing.
    """
    import zenoh

    from schemas import TransportError, zenoh_config

    config = zenoh_config("router", listen=[endpoint])
    config.insert_json5("scouting/delay", "0")
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise TransportError(f"cannot listen on {endpoint}: {exc}; is the port already in "
                             "use? pass --listen auto") from exc


def _let_workers_leave(fleet: Children, told: set[str], timeout: float = 5.0) -> None:
    """Wait for the workers told the run is over; stop at once those never told.

    A worker the coordinator never heard from (it started after the run was decided) holds no
    job and would ask a coordinator that is gone until stopped.
    """
    deadline = time.monotonic() + timeout
    for name, process in fleet.processes.items():
        if name.startswith("worker") and fleet.worker_ids.get(name) not in told:
            process.terminate()
    fleet.wait_for_workers(deadline)


def _start_children(fleet: Children, args: argparse.Namespace, config: Any, run_dir: Path,
                    endpoint: str) -> list[str]:
    """Start the memo store (with --online) and the workers; returns the workers' memo options."""
    memo_argv: list[str] = []
    logs = run_dir / "logs"
    batch = args.batch if args.batch is not None else ONLINE_BATCH if args.online else SIM_BATCH

    def start(name: str, argv: list[str]) -> None:
        fleet.start(name, [*argv, "--log-file", str(logs / f"{name}.log"), "--connect", endpoint,
                           "--prefix", args.prefix])

    if args.online:
        start("memo", ["memo", "serve", "--db", str(run_dir / "memo.sqlite")])
        memo_argv = ["--memo", "--move-s", str(args.move_s), "--memo-entry", args.memo_entry,
                     "--journal-dir", str(run_dir / "journals")]
    for index in range(args.workers):
        worker_id = f"{config.run[:40]}-w{index}"
        own = ["--memo-space", worker_id] if args.online and args.memo_per_worker else []
        fleet.worker_ids[f"worker-{index}"] = worker_id
        start(f"worker-{index}", ["worker", "--robot", "sim", "--run", config.run, "--id",
                                  worker_id, "--batch", str(batch), *memo_argv, *own])
    return memo_argv


class _Watch:
    """Stops the coordinator (it checkpoints first) once every worker has exited, some failed."""

    def __init__(self, fleet: Children, service: Any) -> None:
        self.fleet, self.service = fleet, service
        self.fired = False
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True, name="watch-workers")
        self._thread.start()

    def _watch(self) -> None:
        while not self._done.wait(0.1):
            if self.fleet.workers_failed():
                self.fired = True
                self.service.stop()
                return

    def stop(self) -> None:
        self._done.set()
        self._thread.join()


def _wait_for_memo(session: Any, prefix: str) -> None:
    from memo_store import wait_for_store
    from schemas import Keys

    wait_for_store(session, Keys(prefix), timeout_s=20.0)


def _memo_summary(session: Any, prefix: str) -> dict[str, Any]:
    """The store's statistics (once every worker has handed in its counts)."""
    from memo_store import query_stats
    from schemas import Keys

    stats = query_stats(session, Keys(prefix))
    return {**stats["totals"], "spaces": stats["spaces"]}


class _Progress:
    """One live line on stderr: evaluations, generation-equivalents, best fitness."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.last = 0.0

    def show(self, status: Any) -> None:
        now = time.monotonic()
        if not self.enabled or (not self.tty and now - self.last < 2.0
                                and status.state != "done"):
            return
        self.last = now
        line = (f"{status.run}: evals {status.evaluations:>6}  gen {status.generations:6.2f}  "
                f"best {best_text(status):>8}  workers {status.workers}  "
                f"{'done: ' + status.stop_reason if status.state == 'done' else ''}")
        if self.tty:
            sys.stderr.write("\r" + line.ljust(100))
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")


def _print(summary: dict[str, Any], as_json: bool) -> None:
    from ._cmd_fleet import _print_summary

    _print_summary(summary, as_json)
