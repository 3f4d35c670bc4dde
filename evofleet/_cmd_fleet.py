"""Sub-commands of the fleet itself: router, coordinator, worker, status, eval, up."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from ._common import (
    ENDPOINT_HELP,
    VERBOSE_HELP,
    add_zenoh_options,
    connect,
    default_endpoint,
    install_stop_handlers,
    keys_of,
    setup_logging,
)

__all__ = ["add_experiment_options", "best_text", "register", "run_config_from"]


def register(subparsers: Any) -> None:
    _router_parser(subparsers)
    _coordinator_parser(subparsers)
    _worker_parser(subparsers)
    _status_parser(subparsers)
    _eval_parser(subparsers)
    from ._up import register_up

    register_up(subparsers)


# ------------------------------------------------------------------ router
def _router_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("router", help="run a zenoh router for the fleet")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default {ENDPOINT_HELP})")
    p.add_argument("--zenoh-config", metavar="FILE", help="a zenoh JSON5 config file")
    p.add_argument("-v", "--verbose", action="count", default=0, help=VERBOSE_HELP)
    p.add_argument("--log-file", type=Path, help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_router)


def cmd_router(args: argparse.Namespace) -> int:
    from schemas import open_session

    setup_logging(args.verbose, args.log_file)
    listen = args.listen or ([] if args.zenoh_config else [default_endpoint()])
    with open_session("router", listen=listen, config_file=args.zenoh_config):
        stopped = install_stop_handlers(lambda: None)
        print(f"router listening on {', '.join(listen) or 'the configured endpoints'}",
              flush=True)
        stopped.wait()
    return 0


# ------------------------------------------------------------------ coordinator
def add_experiment_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("experiment")
    g.add_argument("--config", metavar="FILE", help="a TOML run file (see examples/runs/)")
    g.add_argument("--task", help="task to evolve (default reaching)")
    g.add_argument("--env", help="environment: A..E or a .world file (default A)")
    g.add_argument("--seed", type=int, help="seed of the run (default 1)")
    g.add_argument("--run", help="run id (default <task>-<env>-s<seed>-<time>)")
    g.add_argument("--population", type=int, help="population size (default 200)")
    g.add_argument("--max-evaluations", type=int, help="evaluation budget (default none)")
    g.add_argument("--runs-dir", default="runs", type=Path,
                   help="where run directories are made (default ./runs)")


def run_config_from(args: argparse.Namespace) -> Any:
    from coordinator import RunConfig, default_run_id, load_run_config, with_gp

    if args.config:
        config = load_run_config(args.config, run=args.run, task=args.task, env=args.env,
                                 seed=args.seed)
    else:
        task, env = args.task or "reaching", args.env or "A"
        seed = args.seed if args.seed is not None else 1
        config = RunConfig(run=args.run or default_run_id(task, env, seed), task=task,
                           env=env, seed=seed)
    return with_gp(config, population=args.population, max_evaluations=args.max_evaluations)


def _coordinator_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("coordinator", help="run one experiment's coordinator")
    add_experiment_options(p)
    p.add_argument("--resume", metavar="RUN_DIR", type=Path,
                   help="continue the run saved in RUN_DIR (its checkpoint and result log)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    p.add_argument("--quiet", action="store_true", help="print no summary")
    p.add_argument("-v", "--verbose", action="count", default=0, help=VERBOSE_HELP)
    p.add_argument("--log-file", type=Path, help=argparse.SUPPRESS)
    add_zenoh_options(p)
    p.set_defaults(func=cmd_coordinator)


def cmd_coordinator(args: argparse.Namespace) -> int:
    from coordinator import CoordinatorService, config_of_run_dir

    setup_logging(args.verbose, args.log_file)
    if args.resume:
        config, run_dir = config_of_run_dir(args.resume), args.resume
    else:
        config = run_config_from(args)
        run_dir = args.runs_dir / config.run
        if (run_dir / "checkpoint.msgpack").exists():
            print(f"evofleet coordinator: {run_dir} already holds a run; continue it with "
                  f"--resume {run_dir} or choose another --run", file=sys.stderr)
            return 2
    with connect(args) as session:
        service = CoordinatorService(session, config, run_dir, keys=keys_of(args),
                                     resume=bool(args.resume))
        install_stop_handlers(service.stop)
        summary = service.run()
    if not args.quiet:
        _print_summary(summary, args.json)
    return 0


def _print_summary(summary: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary), flush=True)
        return
    verdict = "solved" if summary["solved"] else f"stopped ({summary['stop_reason']})"
    print(f"run {summary['run']}: {verdict} after {summary['evaluations']} evaluations "
          f"({summary['generations']:.1f} generation-equivalents, {summary['wall_s']:.1f} s)\n"
          f"best fitness {summary['best_fitness']:.2f}: {summary['best_program']}\n"
          f"run directory: {summary['run_dir']}", flush=True)


# ------------------------------------------------------------------ worker
def _worker_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("worker", help="evaluate jobs on a robot")
    p.add_argument("--robot", choices=["sim"], default="sim",
                   help="robot backing this worker (sim: the ideal simulated arm)")
    p.add_argument("--run", help="only work for this run (default: any run that answers)")
    p.add_argument("--id", dest="worker_id", help="worker id (default <host>-<pid>)")
    p.add_argument("--batch", type=int, default=8, help="jobs asked for per request (default 8)")
    p.add_argument("--stay", action="store_true", help="keep serving after the run ends")
    memo = p.add_argument_group("memo (on-line evaluation)")
    memo.add_argument("--memo", action="store_true",
                      help="evaluate through the shared memo store, treating the robot as "
                      "physical: every physical or sync move costs robot time")
    memo.add_argument("--move-s", type=float, default=1.0,
                      help="robot time of one physical or sync move, s (default 1)")
    memo.add_argument("--real-time", action="store_true",
                      help="really wait for the robot time of each move")
    memo.add_argument("--memo-space", metavar="NAME",
                      help="memo space name (default: derived from the robot, its world and "
                      "calibration); robots given the same name share their observations")
    memo.add_argument("--memo-entry", choices=["step", "line"], default="step",
                      help="how a miss's physical move enters the unknown configuration: "
                      "'step', one servo step of one joint from a known-free neighbour "
                      "(default), or 'line', a straight move from wherever the robot sees it "
                      "along known-free configurations (fewer sync moves)")
    memo.add_argument("--journal-dir", type=Path, default=Path("journals"),
                      help="where unacknowledged observations are journalled (default "
                      "./journals)")
    p.add_argument("--record", metavar="FILE",
                   help="append a JSON line per acknowledged result (job id, verdict) to FILE")
    p.add_argument("-v", "--verbose", action="count", default=0, help=VERBOSE_HELP)
    p.add_argument("--log-file", type=Path, help=argparse.SUPPRESS)
    add_zenoh_options(p)
    p.set_defaults(func=cmd_worker)


def cmd_worker(args: argparse.Namespace) -> int:
    from workers import Worker, WorkerConfig, default_worker_id

    setup_logging(args.verbose, args.log_file)
    config = WorkerConfig(worker_id=args.worker_id or default_worker_id(), run=args.run,
                          batch=args.batch, exit_when_done=not args.stay, record=args.record)
    with connect(args) as session:
        backend = _backend(args, session, config.worker_id)
        worker = Worker(session, backend, config, keys=keys_of(args))
        install_stop_handlers(worker.stop_event.set)
        try:
            evaluated = worker.run()
        finally:
            backend.close()
    if worker.failed:
        print(f"worker {config.worker_id}: stopped after {evaluated} evaluations: "
              f"{worker.failed}", file=sys.stderr)
        return 1
    print(f"worker {config.worker_id}: {evaluated} evaluations", file=sys.stderr)
    return 0


def _backend(args: argparse.Namespace, session: Any, worker_id: str) -> Any:
    from workers import SimBackend

    if not args.memo:
        return SimBackend()
    from robot_agents import SimArm
    from workers import MemoBackend, RobotClock

    clock = RobotClock(move_s=args.move_s, real_time=args.real_time)
    return MemoBackend(session, lambda world: SimArm(world, robot_id=f"sim-{worker_id}"),
                       keys=keys_of(args), journal_dir=args.journal_dir / worker_id,
                       clock=clock, space=args.memo_space, entry=args.memo_entry)


# ------------------------------------------------------------------ status
def _status_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("status", help="show the runs of the fleet")
    p.add_argument("--run", help="only this run (default: every run)")
    p.add_argument("--json", action="store_true", help="one JSON object per run and line")
    p.add_argument("--timeout", type=float, default=3.0,
                   help="seconds to wait for answers (default 3)")
    add_zenoh_options(p)
    p.set_defaults(func=cmd_status)


def cmd_status(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from schemas import SchemaError, Status

    with connect(args) as session:
        replies = list(session.get(keys_of(args).status(args.run or "*"), timeout=args.timeout))
    statuses = []
    for reply in replies:
        if reply.ok is None:
            continue
        try:
            statuses.append(Status.decode(reply.ok.payload.to_bytes()))
        except SchemaError as exc:
            print(f"evofleet status: ignoring a bad status reply: {exc.reason}", file=sys.stderr)
    if not statuses:
        print("evofleet status: no run answered (is a coordinator running and connected to "
              "the same router?)", file=sys.stderr)
        return 1
    for status in sorted(statuses, key=lambda s: s.run):
        if args.json:
            print(json.dumps(asdict(status)))
        else:
            print(f"{status.run}  {status.state:<7}  task {status.task} env {status.env}  "
                  f"evals {status.evaluations}  gen {status.generations:.1f}  "
                  f"best {best_text(status)}  workers {status.workers}  "
                  f"jobs out {status.leased}")
    return 0


def best_text(status: Any) -> str:
    """The best fitness so far, or ``-`` before the first result."""
    return f"{status.best_fitness:.2f}" if status.evaluations else "-"


# ------------------------------------------------------------------ eval
def _eval_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("eval", help="run one program on the simulated arm")
    p.add_argument("--env", default="A",
                   help="environment: A..E or a .world file (default A)")
    p.add_argument("--program", required=True, help="program text, e.g. '(IF Closer Sp Sm)'")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_eval)


def cmd_eval(args: argparse.Namespace) -> int:
    from robot_agents import ArmGeometry, load_world
    from schemas import Program
    from workers import GeometrySource, evaluate

    world = load_world(args.env)
    program = Program.from_text(args.program)
    geometry = ArmGeometry(world)
    started = time.perf_counter()
    outcome = evaluate(program, GeometrySource(geometry), world.start, world.steps)
    result = {"env": world.name, "program": program.to_text(), "fitness": outcome.fitness,
              "distance": round(outcome.distance, 4), "moves": outcome.moves,
              "solved": outcome.solved, "final": list(outcome.final),
              "eval_ms": round((time.perf_counter() - started) * 1e3, 3)}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"fitness {result['fitness']:.2f}  distance {result['distance']:.2f} px  "
              f"moves {result['moves']}  {'solved' if outcome.solved else 'not solved'}")
    return 0
