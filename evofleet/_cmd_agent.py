"""``evofleet agent``: attach one physical arm (servo controller + camera) to a running fleet.

The agent opens the controller's serial port exclusively, reads the camera with
``cv2.VideoCapture``, calibrates it (or loads a saved calibration) and hosts a worker that pulls
jobs from the fleet's coordinator and evaluates them on the arm through the shared memo: hits are
virtual moves, misses move the arm, and its observations go to the memo space (``--space``, or
the name derived from the arm, its world and its calibration). Only one agent drives a robot:
besides the port lock it holds the liveliness token ``<prefix>/agents/<agent>/driver``, and an
agent of the same name elsewhere is refused.

The servos are stopped on any failure, on SIGINT/SIGTERM and at exit. When the controller or the
camera fails during a job, the job is handed back to the coordinator (another worker redoes it),
nothing the job observed is written to the memo, and the agent exits with status 1. When the run
is over the agent ends the evaluation under way between two moves and exits with status 0.
"""

from __future__ import annotations

import argparse
import atexit
import json
import logging
import re
import socket
import sys
from pathlib import Path
from typing import Any

from ._common import (
    VERBOSE_HELP,
    add_zenoh_options,
    connect,
    install_stop_handlers,
    keys_of,
    setup_logging,
)

__all__ = ["AGENT_EXAMPLE", "agent_driver_key", "default_agent_id", "register"]

log = logging.getLogger("evofleet.agent")

DESCRIPTION = """\
Attach one physical arm (a serial servo controller and a camera looking down on it) to a
running fleet: the agent pulls jobs from the run's coordinator and evaluates them on the arm
through the shared memo, one at a time. The servos are stopped on any failure, on Ctrl-C and
at exit. Exit status: 0 when the run is over or a signal stopped the agent, 1 when the robot
failed (the job is handed back), 2 for bad arguments, a port or agent id in use, or a
calibration that does not load."""

AGENT_EXAMPLE = """\
evofleet agent --driver ssc32 --port /dev/pts/7 \\
    --camera http://127.0.0.1:40123/camera.mjpg \\
    --calibrate-from http://127.0.0.1:40123/calibration.mjpg --calibration-interval 0 \\
    --calibration camera.json --world A --space arm3.lab --run lab \\
    --move-ms 100 --reset-ms 300"""
"""The README's walkthrough command, with the addresses ``evofleet emulate ssc32`` printed."""


def register(subparsers: Any) -> None:
    """Add ``agent`` to the ``evofleet`` command's subparsers."""
    p = subparsers.add_parser(
        "agent", help="attach a physical arm (serial servo controller + camera) to the fleet",
        description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example, with the addresses `evofleet emulate ssc32` printed:\n\n"
        + "\n".join("  " + line for line in AGENT_EXAMPLE.splitlines()))
    robot = p.add_argument_group("robot")
    robot.add_argument("--driver", choices=_drivers(),
                       help="servo controller: Lynxmotion SSC-32/SSC-32U or Pololu Maestro")
    robot.add_argument("--port", metavar="DEV", help="the controller's serial port")
    robot.add_argument("--baud", type=int, help="baud rate (default 115200)")
    robot.add_argument("--servo-map", metavar="FILE", type=Path,
                       help="servo calibration JSON (default: channels 0, 1, 2 = shoulder, "
                       "elbow, wrist; 1500 µs at position 30, 100/3 µs per position)")
    robot.add_argument("--camera", metavar="INDEX|URL",
                       help="camera device index (0 = /dev/video0) or stream URL for "
                       "cv2.VideoCapture")
    robot.add_argument("--calibration", metavar="FILE", type=Path,
                       help="camera calibration JSON: loaded, or written by --calibrate-from")
    robot.add_argument("--calibrate-from", metavar="INDEX|URL",
                       help="calibrate the camera from this camera or stream showing a 9x6 "
                       "chessboard at many poses")
    robot.add_argument("--calibration-interval", type=float, default=0.5, metavar="S",
                       help="seconds between the frames read for the calibration, time to "
                       "move the board (default 0.5; 0 for a stream that moves it itself)")
    robot.add_argument("--calibrate-only", action="store_true",
                       help="calibrate, save to --calibration and exit")
    robot.add_argument("--world", default="A",
                       help="the arm's environment: A..E or a .world file (default A); jobs "
                       "of another environment are refused")
    robot.add_argument("--move-ms", type=float, default=1000.0,
                       help="duration of one servo move, ms (default 1000, as the seed's arm: "
                       "an evaluation then takes about a minute; 100 for the emulator)")
    robot.add_argument("--reset-ms", type=float, default=2000.0,
                       help="duration of the move to the start configuration, ms (default 2000)")
    robot.add_argument("--vision-retries", type=int, default=3,
                       help="further frames tried when the arm is not found in one (default 3)")
    work = p.add_argument_group("work")
    work.add_argument("--id", dest="agent_id",
                      help="agent (and worker) id (default <host>-<port>)")
    work.add_argument("--space", help="memo space name (default: derived from the arm, its "
                      "world and calibration); agents given the same name share it")
    work.add_argument("--run", help="only work for this run (default: any run that answers)")
    work.add_argument("--stay", action="store_true", help="keep serving after the run ends")
    work.add_argument("--journal-dir", type=Path, default=Path("journals"),
                      help="where unacknowledged observations are journalled (default "
                      "./journals)")
    work.add_argument("--record", metavar="FILE",
                      help="append a JSON line per acknowledged result to FILE")
    p.add_argument("--json", action="store_true",
                   help="print the closing summary as one JSON line on stdout")
    p.add_argument("-v", "--verbose", action="count", default=0, help=VERBOSE_HELP)
    p.add_argument("--log-file", type=Path, help=argparse.SUPPRESS)
    add_zenoh_options(p)
    p.set_defaults(func=cmd_agent)


def _drivers() -> tuple[str, ...]:
    from robot_agents import AGENT_DRIVERS

    return tuple(AGENT_DRIVERS)


def default_agent_id(port: str) -> str:
    """``<host>-<port path without /dev/>``, as a worker id."""
    host = socket.gethostname().split(".")[0]
    name = port.removeprefix("/dev/")
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", f"{host}-{name}").strip("-")[:64]


def agent_driver_key(prefix: str, agent_id: str) -> str:
    """The liveliness token an agent holds while it drives its robot."""
    return f"{prefix}/agents/{agent_id}/driver"


def _fail(message: str) -> int:
    print(f"evofleet agent: {message}", file=sys.stderr)
    return 2


def cmd_agent(args: argparse.Namespace) -> int:
    from robot_agents import camera_source, load_world

    setup_logging(args.verbose, args.log_file)
    if args.camera is None and not args.calibrate_only:
        return _fail("give --camera INDEX|URL")
    source = camera_source(args.calibrate_from) if args.calibrate_from else None
    if args.calibrate_only:
        if source is None or args.calibration is None:
            return _fail("--calibrate-only needs --calibrate-from and --calibration")
        _calibration(args, source)
        return 0
    if not args.driver or not args.port:
        return _fail(f"give --driver {'|'.join(_drivers())} and --port DEV")
    world = load_world(args.world)  # before anything is opened: a wrong name fails at once
    agent_id = args.agent_id or default_agent_id(args.port)
    with connect(args) as session:
        key = agent_driver_key(args.prefix, agent_id)
        if _token_held(session, key):
            return _fail(f"agent {agent_id} already drives its robot ({key} is held); stop it "
                         "first, or give this agent another --id")
        calibration = _calibration(args, source)
        arm = _open_arm(args, agent_id, world, calibration)
        token = session.liveliness().declare_token(key)
        try:
            return _serve(args, session, agent_id, arm)
        finally:
            arm.close()
            atexit.unregister(arm.driver.stop)
            token.undeclare()


def _calibration(args: argparse.Namespace, source: int | str | None) -> Any:
    """The camera's calibration, made from ``source`` or loaded; says which and how good."""
    from robot_agents import load_or_calibrate

    if source is not None:
        print(f"calibrating the camera from {source} (a chessboard of 9 x 6 inner corners at "
              "many poses) ...", file=sys.stderr, flush=True)
    calibration = load_or_calibrate(args.calibration, source,
                                    interval_s=args.calibration_interval)
    where = (f"saved to {args.calibration}" if source is not None and args.calibration
             else f"loaded from {args.calibration}" if source is None else "not saved")
    quality = "good" if calibration.rms_px < 0.5 else "recalibrate: above 0.5 px is poor"
    print(f"camera calibration: {calibration.views} views, reprojection error "
          f"{calibration.rms_px:.3f} px ({quality}), {where}", file=sys.stderr, flush=True)
    return calibration


def _token_held(session: Any, key: str) -> bool:
    return any(reply.ok is not None for reply in session.liveliness().get(key, timeout=1.0))


def _open_arm(args: argparse.Namespace, agent_id: str, world: Any, calibration: Any) -> Any:
    """The arm on its port (locked) and camera; the servos stop at exit whatever happens."""
    from robot_agents import (
        AgentArm,
        PhysicalSettings,
        ServoMap,
        VideoCaptureCamera,
        camera_source,
        load_servo_map,
        open_driver,
    )

    servo_map = load_servo_map(args.servo_map) if args.servo_map else ServoMap.default()
    driver = open_driver(args.driver, args.port, servo_map, baudrate=args.baud)
    atexit.register(driver.stop)
    try:
        camera = VideoCaptureCamera(camera_source(args.camera))
    except BaseException:
        driver.close()
        raise
    settings = PhysicalSettings(move_ms=args.move_ms, reset_ms=args.reset_ms,
                                vision_retries=args.vision_retries)
    return AgentArm(world, driver, camera, calibration, robot_id=agent_id, settings=settings)


def _serve(args: argparse.Namespace, session: Any, agent_id: str, arm: Any) -> int:
    """Host the worker until the run ends, a signal comes or the arm fails."""
    from robot_agents import same_workspace
    from workers import EvaluationFailed, RobotClock, Worker, WorkerConfig

    def robot_for(world: Any) -> Any:
        if not same_workspace(world, arm.world):
            raise EvaluationFailed(f"agent {agent_id} works in environment {arm.world.name} "
                                   f"but the run asks for {world.name}: start the agent with "
                                   "the run's --world")
        return arm

    backend = _progress_backend()(session, robot_for, keys=keys_of(args),
                                  journal_dir=args.journal_dir / agent_id,
                                  clock=RobotClock(move_s=args.move_ms / 1000.0),
                                  space=args.space)
    # one job at a time, none read ahead: a physical evaluation is long, the other jobs are
    # better done by other workers meanwhile
    config = WorkerConfig(worker_id=agent_id, run=args.run, batch=1, read_ahead=False,
                          exit_when_done=not args.stay, record=args.record)
    worker = Worker(session, backend, config, keys=keys_of(args),
                    on_run_over=lambda run: arm.cancel(f"run {run} is over"))

    def stop() -> None:
        arm.halt("signal")
        worker.stop_event.set()

    signalled = install_stop_handlers(stop)
    print(f"agent {agent_id}: driving {args.driver} on {args.port}, camera {args.camera}, "
          f"world {arm.world.name}; an evaluation makes up to {arm.world.steps} moves of "
          f"{args.move_ms:g} ms; waiting for jobs{f' of run {args.run}' if args.run else ''}",
          file=sys.stderr, flush=True)
    try:
        evaluated = worker.run()
    finally:
        arm.stop()
        sources, space = backend.sources(), backend.space
        _close(backend)
    summary = _summary(agent_id, space, arm, sources, evaluated, worker.failed,
                       signalled.is_set())
    if args.json:
        print(json.dumps(summary), flush=True)
    if worker.failed and arm.halted is None:
        print(f"agent {agent_id}: stopped after {evaluated} evaluations: {worker.failed}",
              file=sys.stderr)
        return 1
    ended = "stopped by a signal" if signalled.is_set() else "the run is over"
    print(f"agent {agent_id}: {ended}; {evaluated} evaluations, {summary['physical_moves']} "
          f"physical moves into memo space {summary['space']}", file=sys.stderr)
    return 0


def _progress_backend() -> Any:
    """The memo backend, printing one line per finished evaluation."""
    from workers import MemoBackend

    class ProgressBackend(MemoBackend):
        finished = 0

        def evaluate(self, batch: Any, job: Any) -> Any:
            result = super().evaluate(batch, job)
            self.finished += 1
            memo = self.sources()[0].evaluation if self.sources() else None
            moves = memo.physical_moves + memo.sync_moves if memo else 0
            print(f"  evaluation {self.finished} (job {job.job_id}): fitness "
                  f"{result.fitness:.2f}, {moves} arm moves, {result.eval_s:.1f} s",
                  file=sys.stderr, flush=True)
            return result

    return ProgressBackend


def _close(backend: Any) -> None:
    """Hand the memo what the finished evaluations observed (the journal keeps the rest)."""
    from memo_store import MemoError
    from schemas import TransportError

    try:
        backend.close()
    except (MemoError, TransportError) as exc:
        log.warning("memo store unreachable at exit, observations kept in the journal: %s", exc)


def _summary(agent_id: str, space: str, arm: Any, sources: list[Any], evaluated: int,
             failed: str | None, signalled: bool) -> dict[str, Any]:
    totals = [s.totals for s in sources]
    return {
        "agent": agent_id, "space": space, "evaluations": evaluated,
        "physical_moves": sum(t.physical_moves for t in totals),
        "sync_moves": sum(t.sync_moves for t in totals),
        "lookups": sum(t.lookups for t in totals), "hits": sum(t.hits for t in totals),
        "observations_recorded": sum(t.physical_moves + t.sync_moves for t in totals),
        "discarded_evaluations": sum(s.aborted for s in sources),
        "discarded_observations": sum(s.discarded_observations for s in sources),
        "invalid_frames": arm.invalid_frames, "arm_moves": arm.moves,
        "stop_attempts": arm.driver.stop_attempts,
        "late_replies": getattr(arm.driver, "late_replies", 0),
        "signalled": signalled, "failed": failed}
