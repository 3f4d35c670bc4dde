"""``evofleet emulate ssc32|maestro``: an emulated servo controller and camera for the arm.

Opens a pseudo-terminal that speaks the controller's protocol and drives the emulated arm, and
serves the arm's camera as MJPEG on 127.0.0.1. It prints where to connect, one ``key value``
per line, then ``ready``::

    serial /dev/pts/7
    camera http://127.0.0.1:40123/camera.mjpg
    calibration http://127.0.0.1:40123/calibration.mjpg
    ready

and serves until SIGINT or SIGTERM. Point a driver at the serial path (pyserial) and
``cv2.VideoCapture`` at the camera URL; the calibration URL shows a chessboard through the same
lens. ``--noise`` scales every real-world difficulty of the emulated arm (0 = ideal).
"""

from __future__ import annotations

import argparse
import signal
import sys
from types import FrameType
from typing import Any

__all__ = ["add_arguments", "main", "register", "run"]

DESCRIPTION = """\
Emulate a servo controller and the camera of the arm: a pseudo-terminal that answers as the
controller does, driving an emulated arm (servo offsets, backlash, link lengths off nominal,
lens distortion, noisy marks, uneven light), whose camera is served as MJPEG on 127.0.0.1.
It prints where to connect, then serves until Ctrl-C or SIGTERM:

  serial /dev/pts/7
  camera http://127.0.0.1:40123/camera.mjpg
  calibration http://127.0.0.1:40123/calibration.mjpg
  ready

Give the serial path to `evofleet agent --port`, the camera URL to --camera and the
calibration URL (a chessboard through the same lens) to --calibrate-from."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``emulate`` command's arguments."""
    parser.add_argument("device", choices=_devices(),
                        help="controller to emulate: Lynxmotion SSC-32 or Pololu Maestro")
    parser.add_argument("--world", default="A",
                        help="environment: a shipped name (A..E) or a .world file (default A)")
    parser.add_argument("--noise", type=float, default=1.0,
                        help="scale of every noise source, 0 = ideal arm and camera (default 1)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the emulated arm's errors (default 0)")
    parser.add_argument("--camera-port", type=int, default=0,
                        help="TCP port of the MJPEG camera on 127.0.0.1 (default: a free one)")
    parser.add_argument("--fps", type=float, default=15.0,
                        help="frames per second of the camera stream (default 15)")


def _devices() -> tuple[str, ...]:
    from robot_agents import EMULATED_DEVICES

    return tuple(EMULATED_DEVICES)


def register(subparsers: Any) -> None:
    """Add ``emulate`` to the ``evofleet`` command's subparsers."""
    parser = subparsers.add_parser(
        "emulate", help="emulate a servo controller and camera of the arm",
        description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Serve the emulator until SIGINT/SIGTERM; 0 on a clean stop, 2 on bad arguments."""
    from robot_agents import NoiseModel, RobotError, load_world
    from robot_agents._device_emulators import DeviceEmulator

    try:
        world = load_world(args.world)
        noise = NoiseModel().scaled(args.noise)
        emulator = DeviceEmulator(args.device, world, noise, args.seed,
                                  camera_port=args.camera_port, fps=args.fps)
    except (RobotError, ValueError) as exc:
        print(f"evofleet emulate: {exc}", file=sys.stderr)
        return 2

    def on_signal(signum: int, frame: FrameType | None) -> None:
        emulator.shutdown()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        emulator.announce(sys.stdout)
        emulator.serve()
    finally:
        emulator.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m evofleet._cmd_emulate ssc32 ...``."""
    parser = argparse.ArgumentParser(prog="evofleet emulate", description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
