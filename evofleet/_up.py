"""``evofleet up``: a whole local fleet (router, coordinator, N workers) as spawned processes.

Children are started with the ``spawn`` context (zenoh sessions are not fork-safe), each logs
to ``<run_dir>/logs/``, and only the processes started here are ended, by their own handles.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

from ._cmd_fleet import add_experiment_options, run_config_from
from ._common import install_stop_handlers
from ._processfleet import wait_for_port

__all__ = ["register_up"]


def register_up(subparsers: Any) -> None:
    p = subparsers.add_parser("up", help="run a local fleet to the end of one experiment")
    add_experiment_options(p)
    p.add_argument("--workers", type=int, default=2, help="simulated workers (default 2)")
    p.add_argument("--listen", default="tcp/127.0.0.1:7447",
                   help="router endpoint (default tcp/127.0.0.1:7447; 'auto' picks a free port)")
    p.add_argument("--batch", type=int, default=8, help="jobs per worker request")
    p.add_argument("--online", action="store_true",
                   help="evaluate through a memo store started with the fleet, the simulated "
                   "arm treated as a physical robot (every physical or sync move costs robot "
                   "time); the summary gains a 'memo' object")
    p.add_argument("--move-s", type=float, default=1.0,
                   help="with --online: robot time of one physical or sync move, s")
    p.add_argument("--memo-entry", choices=["step", "line"], default="step",
                   help="with --online: how a miss's physical move enters the unknown "
                   "configuration (see `evofleet worker --help`)")
    p.add_argument("--memo-per-worker", action="store_true",
                   help="with --online: each worker its own memo space (named after the "
                   "worker) instead of one shared by all, to measure what sharing buys")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line last")
    p.add_argument("--quiet", action="store_true", help="no live progress line")
    p.add_argument("--prefix", default="evofleet", help="key expression prefix")
    p.set_defaults(func=cmd_up)


def _child(argv: list[str]) -> None:
    """Entry point of every spawned child: the same command line as by hand.

    A crash is written to the child's own log as well, since its stderr may not be watched.
    """
    import logging

    from .cli import main

    try:
        code = main(argv)
    except BaseException:
        logging.getLogger("evofleet").exception("%s crashed", argv[0])
        raise
    sys.exit(code)


class _Fleet:
    """The processes of one local fleet."""

    def __init__(self, endpoint: str, prefix: str, log_dir: Path) -> None:
        self.ctx = mp.get_context("spawn")
        self.endpoint = endpoint
        self.prefix = prefix
        self.log_dir = log_dir
        self.children: dict[str, mp.process.BaseProcess] = {}

    def start(self, name: str, argv: list[str]) -> mp.process.BaseProcess:
        full = [*argv, "--log-file", str(self.log_dir / f"{name}.log")]
        if argv[0] != "router":
            full += ["--connect", self.endpoint, "--prefix", self.prefix]
        process = self.ctx.Process(target=_child, args=(full,), name=name, daemon=False)
        process.start()
        self.children[name] = process
        return process

    def workers_failed(self) -> bool:
        """No worker is left and at least one of them crashed."""
        workers = [p for name, p in self.children.items() if name.startswith("worker")]
        return not any(p.is_alive() for p in workers) and any(p.exitcode for p in workers)

    def stop(self, timeout: float = 5.0) -> None:
        """Give each child ``timeout`` to finish on its own, then SIGTERM, then SIGKILL.

        The router goes last, and is not waited for: it never exits by itself.
        """
        ordered = sorted(self.children.items(), key=lambda item: item[0] == "router")
        for name, process in ordered:
            process.join(0.0 if name == "router" else timeout)
            for end in (process.terminate, process.kill):
                if process.is_alive():
                    end()
                    process.join(timeout)


def _port_free(endpoint: str) -> bool:
    import socket

    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    with socket.socket() as sock:
        try:
            sock.bind((host, int(port)))
        except OSError:
            return False
    return True


def cmd_up(args: argparse.Namespace) -> int:
    from schemas import free_endpoint

    config = run_config_from(args)
    endpoint = free_endpoint() if args.listen == "auto" else args.listen
    if not endpoint.startswith("tcp/"):
        print("evofleet up: --listen must be a tcp/HOST:PORT endpoint", file=sys.stderr)
        return 2
    if not _port_free(endpoint):
        print(f"evofleet up: {endpoint} is in use (another fleet?); pass --listen auto or "
              "another port", file=sys.stderr)
        return 2
    run_dir = args.runs_dir / config.run
    run_dir.mkdir(parents=True, exist_ok=True)
    fleet = _Fleet(endpoint, args.prefix, run_dir / "logs")
    interrupted = install_stop_handlers(lambda: None)
    try:
        summary = _run_fleet(fleet, args, config, run_dir, endpoint, interrupted)
    finally:
        fleet.stop()
    if summary is None:
        print("evofleet up: interrupted; continue with `evofleet coordinator --resume "
              f"{run_dir}` and workers", file=sys.stderr)
        return 130
    _print(summary, args.json)
    return 0 if summary.get("evaluations", 0) > 0 else 1


def _run_fleet(fleet: _Fleet, args: argparse.Namespace, config: Any, run_dir: Path,
               endpoint: str, interrupted: Any) -> dict[str, Any] | None:
    (run_dir / "run_options.json").write_text(json.dumps({"workers": args.workers,
                                                          "endpoint": endpoint}) + "\n")
    fleet.start("router", ["router", "--listen", endpoint])
    wait_for_port(endpoint)
    memo_argv: list[str] = []
    if args.online:
        fleet.start("memo", ["memo", "serve", "--db", str(run_dir / "memo.sqlite")])
        memo_argv = ["--memo", "--move-s", str(args.move_s), "--memo-entry", args.memo_entry,
                     "--journal-dir", str(run_dir / "journals")]
        _wait_for_memo(endpoint, args.prefix)
    coordinator = fleet.start("coordinator", _coordinator_argv(args, config))
    for index in range(args.workers):
        worker_id = f"{config.run[:40]}-w{index}"
        own = ["--memo-space", worker_id] if args.online and args.memo_per_worker else []
        fleet.start(f"worker-{index}", ["worker", "--robot", "sim", "--run", config.run,
                                        "--id", worker_id, "--batch", str(args.batch),
                                        *memo_argv, *own])
    progress = _Progress(enabled=not args.quiet)
    with _session(endpoint) as session:
        from schemas import Keys, Status

        def show(sample: Any) -> None:
            progress.show(Status.decode(sample.payload.to_bytes()))

        subscriber = session.declare_subscriber(Keys(args.prefix).progress(config.run), show)
        workers_failed = False
        while coordinator.is_alive() and not interrupted.is_set():
            coordinator.join(0.1)
            workers_failed = fleet.workers_failed()
            if workers_failed:
                coordinator.terminate()  # SIGTERM: the coordinator checkpoints and stops
                coordinator.join(10)
        subscriber.undeclare()
    progress.close()
    if workers_failed:
        print(f"\nevofleet up: every worker has exited and some failed; see "
              f"{run_dir / 'logs'}; continue with `evofleet coordinator --resume {run_dir}`",
              file=sys.stderr)
    if interrupted.is_set() or workers_failed or coordinator.exitcode != 0:
        if coordinator.exitcode not in (0, None, -15):
            print(f"evofleet up: the coordinator failed (exit {coordinator.exitcode}); see "
                  f"{run_dir / 'logs' / 'coordinator.log'}", file=sys.stderr)
        return None
    summary = json.loads((run_dir / "summary.json").read_text())
    if args.online:
        summary["memo"] = _memo_summary(fleet, endpoint, args.prefix)
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _wait_for_memo(endpoint: str, prefix: str) -> None:
    from memo_store import wait_for_store
    from schemas import Keys

    with _session(endpoint) as session:
        wait_for_store(session, Keys(prefix), timeout_s=20.0)


def _memo_summary(fleet: _Fleet, endpoint: str, prefix: str) -> dict[str, Any]:
    """The store's statistics once every worker has handed in its counts."""
    from memo_store import query_stats
    from schemas import Keys

    for name, process in fleet.children.items():
        if name.startswith("worker"):
            process.join(30.0)
    with _session(endpoint) as session:
        stats = query_stats(session, Keys(prefix))
    return {**stats["totals"], "spaces": stats["spaces"]}


def _coordinator_argv(args: argparse.Namespace, config: Any) -> list[str]:
    argv = ["coordinator", "--quiet", "--run", config.run, "--runs-dir", str(args.runs_dir),
            "--task", config.task, "--env", config.env, "--seed", str(config.seed)]
    if args.config:
        argv += ["--config", args.config]
    if args.population:
        argv += ["--population", str(args.population)]
    if args.max_evaluations:
        argv += ["--max-evaluations", str(args.max_evaluations)]
    return argv


def _session(endpoint: str) -> Any:
    from schemas import open_session

    return open_session("client", connect=[endpoint])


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
                f"best {status.best_fitness:8.2f}  workers {status.workers}  "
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
