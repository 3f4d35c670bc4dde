"""Servo controller emulators on a pseudo-terminal, driving the emulated arm, with its camera.

:class:`DeviceEmulator` opens a pseudo-terminal in raw mode and answers on it byte for byte as
an SSC-32 (:class:`SSC32Protocol`) or a Pololu Maestro (:class:`MaestroProtocol`) would; the
pulses it outputs drive an :class:`EmulatedRig`, whose camera is served as MJPEG on 127.0.0.1:

* ``/camera.mjpg`` the arm (``/camera.jpg`` one frame);
* ``/calibration.mjpg`` the chessboard through the same lens, a new pose every
  ``CALIBRATION_HOLD`` frames, cycling, for the camera calibration (a real camera would be shown
  a printed board instead);
* ``/truth.json`` the emulator's ground truth (true joint positions and mark positions), which
  no real rig has; for measuring the vision.

The emulator keeps its own end of the terminal's client side open, so a client may close the
port and open it again at any time. Protocol details emulated:

* SSC-32: commands end with CR, spaces are ignored, ESC drops a command being typed; group
  moves with ``P``, ``S`` and ``T``; the first pulse on an idle channel jumps there at once (the
  board does not know where the servo is); ``Q`` answers ``+`` until the group's time is over,
  even after ``STOP``; ``QP`` one byte per servo; ``P0`` stops a channel's pulses; ``VER``.
* Maestro: compact and Pololu protocol (device number 12); set target, speed and acceleration
  (acceleration is accepted but ramps are linear), set multiple targets, get position, moving
  state and errors (bit 4 on a malformed command, cleared by reading), go home (pulses off).
  The channel range is 500..2500 us, as if so configured in the Maestro Control Center.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import select
import threading
import tty
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import ClassVar, TextIO

import numpy as np

from ._emulated import EmulatedRig, NoiseModel, ServoBank
from ._mjpeg import MjpegServer
from ._physical import RealClock
from ._world import World

__all__ = [
    "EMULATED_DEVICES",
    "DeviceEmulator",
    "DeviceProtocol",
    "MaestroProtocol",
    "PtyPort",
    "SSC32Protocol",
]

log = logging.getLogger(__name__)

MIN_US, MAX_US = 500.0, 2500.0
CALIBRATION_HOLD = 2
"""Frames the calibration stream shows each chessboard pose for."""


class DeviceProtocol(ABC):
    """A controller's serial protocol: bytes in, answer bytes out, pulses onto a bank."""

    name = "device"

    def __init__(self, bank: ServoBank) -> None:
        self.bank = bank

    @abstractmethod
    def feed(self, data: bytes) -> bytes:
        """Take bytes from the host; return what the device answers."""


class SSC32Protocol(DeviceProtocol):
    """The SSC-32U ASCII protocol."""

    name = "ssc32"
    VERSION = b"SSC32-V2.50USB\r"
    MAX_LINE = 512
    _MOVE = re.compile(r"#(\d+)P(\d+)(?:S(\d+))?")
    _TIME = re.compile(r"T(\d+)$")

    def __init__(self, bank: ServoBank) -> None:
        super().__init__(bank)
        self._line = bytearray()
        self._group_end = 0.0

    def feed(self, data: bytes) -> bytes:
        out = bytearray()
        for byte in data:
            if byte == 0x1B:
                self._line.clear()
            elif byte == 0x0D:
                out += self.execute(bytes(self._line))
                self._line.clear()
            elif len(self._line) < self.MAX_LINE:
                self._line.append(byte)
        return bytes(out)

    def execute(self, line: bytes) -> bytes:
        """Run one command line (without its CR)."""
        text = re.sub(r"[\s]", "", line.decode("ascii", "replace")).upper()
        if not text:
            return b""
        if text == "VER":
            return self.VERSION
        if text == "Q":
            return b"+" if self.bank.clock.now() < self._group_end else b"."
        if text.startswith("QP"):
            return self._query_pulses(text)
        stop = re.fullmatch(r"STOP(\d+)", text)
        if stop:
            if self._channel_ok(int(stop.group(1))):
                self.bank.stop(int(stop.group(1)))
            return b""
        if text.startswith("#"):
            self._group_move(text)
        return b""  # the board ignores what it does not understand

    def _channel_ok(self, channel: int) -> bool:
        return 0 <= channel < min(32, self.bank.channels)

    def _query_pulses(self, text: str) -> bytes:
        if not re.fullmatch(r"(QP\d+)+", text):
            return b""
        out = bytearray()
        for channel in (int(c) for c in re.findall(r"QP(\d+)", text)):
            pulse = self.bank.pulse(channel) if self._channel_ok(channel) else 0.0
            out.append(min(255, round(pulse / 10.0)))
        return bytes(out)

    def _group_move(self, text: str) -> None:
        timed = self._TIME.search(text)
        body = text[:timed.start()] if timed else text
        moves = self._MOVE.findall(body)
        if not moves or "".join(f"#{c}P{p}" + (f"S{s}" if s else "") for c, p, s in moves) != body:
            return  # malformed: the board ignores it
        time_s = int(timed.group(1)) / 1000.0 if timed else 0.0
        longest = time_s
        for channel_text, pulse_text, speed_text in moves:
            channel, pulse = int(channel_text), float(pulse_text)
            if not self._channel_ok(channel):
                continue
            if pulse:
                pulse = min(MAX_US, max(MIN_US, pulse))
            here = self.bank.pulse(channel)
            seconds = time_s
            if speed_text and int(speed_text) > 0 and here:
                seconds = max(seconds, abs(pulse - here) / int(speed_text))
            if not here or not pulse:
                seconds = 0.0
            longest = max(longest, seconds)
            self.bank.set_target(channel, pulse, seconds)
        self._group_end = self.bank.clock.now() + longest


class MaestroProtocol(DeviceProtocol):
    """The Maestro compact protocol (and the Pololu protocol for its device number)."""

    name = "maestro"
    PROTOCOL_ERROR = 1 << 4
    # Data bytes after each command byte (0x9F, set multiple targets, has a count).
    _DATA: ClassVar[dict[int, int]] = {0x84: 3, 0x87: 3, 0x89: 3, 0x90: 1, 0x93: 0, 0xA1: 0,
                                       0xA2: 0}

    def __init__(self, bank: ServoBank, channels: int = 24, device: int = 12) -> None:
        super().__init__(bank)
        self.channels = min(channels, bank.channels)
        self.device = device
        self.errors = 0
        self.speeds = [0] * self.channels
        self.accelerations = [0] * self.channels
        self._command: int | None = None
        self._data = bytearray()
        self._pololu: str | None = None  # None, "device" or "command"
        self._addressed = True

    def feed(self, data: bytes) -> bytes:
        out = bytearray()
        for byte in data:
            out += self._byte(byte)
        return bytes(out)

    def _byte(self, byte: int) -> bytes:
        if byte == 0xAA:
            self._abandon()
            self._pololu = "device"
            return b""
        if self._pololu == "device":
            self._addressed, self._pololu = byte == self.device, "command"
            return b"" if byte < 0x80 else self._fail()
        if self._pololu == "command":
            self._pololu = None
            return self._begin(byte | 0x80) if byte < 0x80 else self._fail()
        if byte >= 0x80:
            self._abandon()
            self._addressed = True
            return self._begin(byte)
        if self._command is None:
            return self._fail()
        self._data.append(byte)
        return self._maybe_run()

    def _abandon(self) -> None:
        if self._command is not None:
            self.errors |= self.PROTOCOL_ERROR
        self._command, self._pololu = None, None
        self._data.clear()

    def _fail(self) -> bytes:
        self.errors |= self.PROTOCOL_ERROR
        self._command, self._pololu = None, None
        self._data.clear()
        return b""

    def _begin(self, command: int) -> bytes:
        if command not in self._DATA and command != 0x9F:
            return self._fail()
        self._command = command
        self._data.clear()
        return self._maybe_run()

    def _needed(self) -> int:
        if self._command == 0x9F:
            return 2 + 2 * self._data[0] if self._data else 1
        return self._DATA[self._command]  # type: ignore[index]

    def _maybe_run(self) -> bytes:
        if len(self._data) < self._needed():
            return b""
        command, data = self._command, bytes(self._data)
        self._command = None
        self._data.clear()
        if not self._addressed:  # a Pololu-protocol command for another device on the line
            return b""
        return self._run(command, data)  # type: ignore[arg-type]

    def _run(self, command: int, data: bytes) -> bytes:
        if command == 0x93:
            return b"\x01" if self.bank.moving(range(self.channels)) else b"\x00"
        if command == 0xA1:
            errors, self.errors = self.errors, 0
            return bytes([errors & 0xFF, errors >> 8 & 0xFF])
        if command == 0xA2:
            for channel in range(self.channels):
                self.bank.set_target(channel, 0.0)
            return b""
        if command == 0x9F:
            count, first = data[0], data[1]
            for i in range(count):
                self._set_target(first + i, data[2 + 2 * i] | data[3 + 2 * i] << 7)
            return b""
        channel = data[0]
        if channel >= self.channels:
            self.errors |= self.PROTOCOL_ERROR
            return b"\x00\x00" if command == 0x90 else b""
        if command == 0x90:
            quarters = round(self.bank.pulse(channel) * 4)
            return bytes([quarters & 0xFF, quarters >> 8 & 0xFF])
        value = data[1] | data[2] << 7
        if command == 0x84:
            self._set_target(channel, value)
        elif command == 0x87:
            self.speeds[channel] = value
        elif command == 0x89:
            self.accelerations[channel] = value
        return b""

    def _set_target(self, channel: int, quarters: int) -> None:
        if channel >= self.channels:
            self.errors |= self.PROTOCOL_ERROR
            return
        if quarters == 0:
            self.bank.set_target(channel, 0.0)
            return
        pulse = min(MAX_US, max(MIN_US, quarters / 4.0))
        here, speed = self.bank.pulse(channel), self.speeds[channel]
        # Speed is in quarter-us per 10 ms: 100 * speed / 4 us per second.
        seconds = abs(pulse - here) / (25.0 * speed) if speed and here else 0.0
        self.bank.set_target(channel, pulse, seconds)


EMULATED_DEVICES: dict[str, Callable[[ServoBank], DeviceProtocol]] = {
    "ssc32": SSC32Protocol,
    "maestro": MaestroProtocol,
}
"""Protocol of each emulated controller, by the name ``evofleet emulate`` takes."""


class PtyPort:
    """A pseudo-terminal in raw mode: the emulator owns the master side, a client opens ``path``."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing: bytes pass as they are
        self.path = os.ttyname(self._slave)

    def read(self, timeout_s: float) -> bytes:
        """Bytes the client wrote, waiting at most ``timeout_s`` (b"" when none)."""
        ready, _, _ = select.select([self._master], [], [], timeout_s)
        if not ready:
            return b""
        try:
            return os.read(self._master, 4096)
        except OSError:  # no client side at the moment
            return b""

    def write(self, data: bytes) -> None:
        """Send ``data`` to the client."""
        view = memoryview(data)
        while view:
            written = os.write(self._master, view)
            view = view[written:]

    def close(self) -> None:
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class DeviceEmulator:
    """An emulated controller on a pseudo-terminal plus the rig's camera over MJPEG."""

    def __init__(self, device: str, world: World, noise: NoiseModel | None = None,
                 seed: int = 0, *, camera_port: int = 0, fps: float = 15.0) -> None:
        if device not in EMULATED_DEVICES:
            raise ValueError(f"unknown device {device!r}: choose {', '.join(EMULATED_DEVICES)}")
        self.device = device
        self.rig = EmulatedRig(world, noise, seed, RealClock())
        self.protocol = EMULATED_DEVICES[device](self.rig.bank)
        self._shown = 0
        self._shown_lock = threading.Lock()
        self.port = PtyPort()
        try:
            self.camera = MjpegServer({"camera": self.rig.frame,
                                       "calibration": self._calibration_frame},
                                      port=camera_port, fps=fps,
                                      documents={"truth.json": self._truth}).start()
        except Exception:
            self.port.close()
            raise
        self._stopping = threading.Event()

    @property
    def serial_path(self) -> str:
        """Device path of the emulated controller's port."""
        return self.port.path

    @property
    def camera_url(self) -> str:
        """MJPEG URL of the arm's camera."""
        return self.camera.url("camera")

    @property
    def calibration_url(self) -> str:
        """MJPEG URL of the calibration chessboard."""
        return self.camera.url("calibration")

    def _calibration_frame(self) -> np.ndarray:
        with self._shown_lock:
            index, self._shown = self._shown, self._shown + 1
        return self.rig.calibration_frame(index // CALIBRATION_HOLD)

    def _truth(self) -> tuple[str, bytes]:
        truth = self.rig.truth()
        body = {"config": list(truth.config), "points": [list(p) for p in truth.points],
                "hit": truth.hit, "see": truth.see, "distance": truth.distance,
                "joint_positions": list(self.rig.joint_positions()),
                "links": list(self.rig.truth_world.links)}
        return "application/json", json.dumps(body).encode()

    def announce(self, out: TextIO) -> None:
        """Print where to connect, one ``key value`` per line, then ``ready``."""
        print(f"serial {self.serial_path}", file=out)
        print(f"camera {self.camera_url}", file=out)
        print(f"calibration {self.calibration_url}", file=out)
        print("ready", file=out, flush=True)

    def serve(self) -> None:
        """Answer the port until :meth:`shutdown`."""
        while not self._stopping.is_set():
            data = self.port.read(0.05)
            if not data:
                continue
            reply = self.protocol.feed(data)
            if reply:
                try:
                    self.port.write(reply)
                except OSError as exc:
                    log.debug("emulator: answer not delivered: %s", exc)

    def shutdown(self) -> None:
        """Make :meth:`serve` return."""
        self._stopping.set()

    def close(self) -> None:
        """Stop serving and release the port and the camera."""
        self.shutdown()
        self.camera.close()
        self.port.close()
