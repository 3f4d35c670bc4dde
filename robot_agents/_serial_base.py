"""What every servo controller driver shares: moves within limits, a stop that always runs.

A driver is used as a context manager (leaving it stops the servos and closes the port), and
:meth:`ServoDriver.guard` also stops them at interpreter exit and on SIGINT/SIGTERM. A serial
driver opened with ``dry=True`` has no port: it logs every command it would send and answers its
own queries as if each move finished at once.

Serial errors are translated at this boundary: a port that fails or vanishes raises
:class:`RobotIOError`, a controller that answers wrongly raises :class:`SerialProtocolError`.
A reply that is late (a busy host or controller) is not a vanished port: a query whose answer
does not come within the read timeout is asked again, after a pause that doubles each time
(``REPLY_BACKOFF_S`` at first), until ``reply_deadline_s`` (``REPLY_DEADLINE_S``, 5 s, by
default) has passed since it was first sent; only then is :class:`SerialProtocolError` raised.
Every query asked here may be asked twice (status, positions, errors, version); a late answer
to the first asking that arrives just as the second is read is the answer to the same question.
"""

from __future__ import annotations

import atexit
import logging
import os
import signal
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Sequence
from types import FrameType, TracebackType
from typing import Any

from ._errors import RobotIOError, RobotStateError, SerialProtocolError
from ._servo_map import ServoMap

__all__ = ["REPLY_BACKOFF_S", "REPLY_DEADLINE_S", "SerialServoDriver", "ServoDriver",
           "StopGuard"]

log = logging.getLogger(__name__)

REPLY_DEADLINE_S = 5.0
"""How long a serial controller may take to answer a query, asked again meanwhile, s."""
REPLY_BACKOFF_S = 0.02
"""Pause before a query is asked again the first time, s (doubled each time, at most 0.5 s)."""


class ServoDriver(ABC):
    """A servo controller driving the joints of one arm through a :class:`ServoMap`."""

    name = "servo controller"

    def __init__(self, servo_map: ServoMap) -> None:
        self.servo_map = servo_map
        self.stop_attempts = 0
        """How many times :meth:`stop` ran (whether or not it reached the servos)."""
        self.last_stop_error: BaseException | None = None
        """Why the most recent stop did not reach the servos, or None."""
        self._commanded: tuple[float, ...] | None = None

    # -- what a controller implements -------------------------------------------------------

    @abstractmethod
    def _send_targets(self, pulses: Sequence[float], seconds: float,
                      start: Sequence[float] | None) -> None:
        """Send one group move: every joint reaches ``pulses`` (us) after ``seconds``."""

    @abstractmethod
    def moving(self) -> bool:
        """True while the controller still moves a servo."""

    @abstractmethod
    def read_pulses(self) -> tuple[float, ...]:
        """Pulse widths the controller outputs now, one per joint, us."""

    @abstractmethod
    def _halt(self) -> None:
        """Freeze every joint where it is (may raise)."""

    def close(self) -> None:  # noqa: B027 - drivers without a port have nothing to release
        """Release the port."""

    # -- shared behaviour -------------------------------------------------------------------

    def move(self, config: Sequence[int], seconds: float) -> float:
        """Start a group move to ``config`` lasting at least ``seconds`` and at most as fast as
        the rate limits allow; returns the duration used, s."""
        pulses = self.servo_map.pulses(config)
        start = self._commanded if self._commanded is not None else self._read_start()
        fastest = (self.servo_map.seconds_between(start, pulses) if start is not None
                   else self.servo_map.worst_case_seconds())
        duration = max(float(seconds), fastest)
        self._send_targets(pulses, duration, start)
        self._commanded = pulses
        return duration

    def _read_start(self) -> tuple[float, ...] | None:
        """Where the controller's outputs are, when it drives every joint (else unknown)."""
        pulses = self.read_pulses()
        return pulses if all(p > 0 for p in pulses) else None

    def stop(self) -> None:
        """Freeze every joint where it is; never raises (a failure is kept in
        ``last_stop_error`` and logged), so it is safe in ``finally`` and signal handlers."""
        self.stop_attempts += 1
        try:
            self._halt()
            self.last_stop_error = None
        except Exception as exc:
            # said once: the stops after a lost port (the job's, the agent's, at exit) would
            # each fail the same way
            report = log.warning if self.last_stop_error is None else log.debug
            self.last_stop_error = exc
            report("%s: stopping the servos failed: %s", self.name, exc)
        self._commanded = None

    def guard(self) -> StopGuard:
        """Stop the servos at interpreter exit and on SIGINT/SIGTERM (until removed)."""
        return StopGuard(self.stop).install()

    def __enter__(self) -> ServoDriver:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        try:
            self.stop()
        finally:
            self.close()


class StopGuard:
    """Runs ``stop`` at interpreter exit and on the given signals, then lets each signal do
    what it did before (KeyboardInterrupt for SIGINT, exit for SIGTERM)."""

    def __init__(self, stop: Callable[[], None],
                 signals: Sequence[signal.Signals] = (signal.SIGINT, signal.SIGTERM)) -> None:
        self._stop = stop
        self._signals = tuple(signals)
        self._previous: dict[signal.Signals, Any] = {}
        self._installed = False

    def install(self) -> StopGuard:
        """Register the exit hook and, in the main thread, the signal handlers."""
        if self._installed:
            return self
        atexit.register(self._run)
        if threading.current_thread() is threading.main_thread():
            for sig in self._signals:
                self._previous[sig] = signal.signal(sig, self._on_signal)
        else:
            log.debug("stop guard outside the main thread: exit hook only, no signal handlers")
        self._installed = True
        return self

    def remove(self) -> None:
        """Undo :meth:`install` (restores the previous signal handlers)."""
        if not self._installed:
            return
        atexit.unregister(self._run)
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()
        self._installed = False

    def _run(self) -> None:
        try:
            self._stop()
        except Exception as exc:  # an exit hook must not raise
            log.warning("stop on exit failed: %s", exc)

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self._run()
        previous = self._previous.get(signal.Signals(signum), signal.SIG_DFL)
        if callable(previous):
            previous(signum, frame)
        elif previous == signal.SIG_DFL:
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            self.remove()
            os.kill(os.getpid(), signum)

    def __enter__(self) -> StopGuard:
        return self.install()

    def __exit__(self, *exc: object) -> None:
        self._run()
        self.remove()


def port_errors() -> tuple[type[BaseException], ...]:
    """What pyserial lets escape when a port fails (termios errors pass through on POSIX)."""
    import serial

    errors: list[type[BaseException]] = [serial.SerialException, OSError]
    try:
        import termios
    except ImportError:  # not POSIX
        return tuple(errors)
    errors.append(termios.error)
    return tuple(errors)


class SerialServoDriver(ServoDriver):
    """A controller on a serial port (pyserial), or in dry mode without one."""

    default_baudrate = 115200

    def __init__(self, port: str | None = None, servo_map: ServoMap | None = None, *,
                 baudrate: int | None = None, read_timeout_s: float = 0.25,
                 write_timeout_s: float = 2.0, dry: bool = False,
                 exclusive: bool = False, reply_deadline_s: float = REPLY_DEADLINE_S) -> None:
        super().__init__(servo_map or ServoMap.default())
        if port is None and not dry:
            raise ValueError(f"{self.name}: give a serial port (e.g. /dev/ttyUSB0) or dry=True")
        self.port_name = port or "(dry)"
        self.dry = dry
        self.read_timeout_s = read_timeout_s
        self.reply_deadline_s = reply_deadline_s
        """How long a query is asked again when its answer is late, s."""
        self.late_replies = 0
        """Queries whose answer did not come within the read timeout and were asked again."""
        self.exclusive = exclusive
        """The port is locked (flock) so that no other process opening it exclusively can."""
        self.history: deque[bytes] = deque(maxlen=256)
        """The most recent commands written (or, dry, logged), oldest first."""
        self._serial: Any = None
        if not dry:
            self._serial = self._open(port or "", baudrate or self.default_baudrate,
                                      read_timeout_s, write_timeout_s)

    def _open(self, port: str, baudrate: int, read_timeout_s: float,
              write_timeout_s: float) -> Any:
        import serial  # lazy: dry mode and the emulators need no pyserial

        failures: tuple[type[BaseException], ...] = (*port_errors(), ValueError)
        try:
            link = serial.serial_for_url(port, baudrate=baudrate, timeout=read_timeout_s,
                                         write_timeout=write_timeout_s,
                                         exclusive=self.exclusive or None)
        except failures as exc:
            if self.exclusive and "exclusively lock" in str(exc):
                raise RobotIOError(f"{self.name}: serial port {port!r} is held by another "
                                   "process (another evofleet agent drives this robot?); stop "
                                   "that one first: only one agent may drive a robot") from exc
            raise RobotIOError(f"{self.name}: cannot open serial port {port!r}: {exc}. Check "
                               "the device path, that it is plugged in, and that you may "
                               "access it (group dialout)") from exc
        try:
            link.reset_input_buffer()
        except port_errors() as exc:
            link.close()
            raise RobotIOError(f"{self.name}: serial port {port!r} fails at once: {exc}") from exc
        return link

    def _write(self, data: bytes) -> None:
        self._require_open()
        self.history.append(data)
        if self.dry:
            log.info("%s dry: %r", self.name, data)
            return
        try:
            self._serial.write(data)
            self._serial.flush()
        except port_errors() as exc:
            raise RobotIOError(f"{self.name} on {self.port_name}: write failed ({exc}); the "
                               "controller may be unplugged or unpowered") from exc

    def _read(self, count: int) -> bytes:
        try:
            data: bytes = self._serial.read(count)
        except port_errors() as exc:
            raise RobotIOError(f"{self.name} on {self.port_name}: read failed ({exc}); the "
                               "controller may be unplugged or unpowered") from exc
        return data

    def _query(self, command: bytes, count: int, what: str) -> bytes:
        """Write ``command`` and read exactly ``count`` answer bytes (stale input dropped),
        asking again with backoff while the answer is late, up to ``reply_deadline_s``."""
        self._require_open()
        deadline = time.monotonic() + self.reply_deadline_s
        pause, asked = REPLY_BACKOFF_S, 0
        while True:
            self._drop_input()
            self._write(command)
            asked += 1
            data = self._read(count)
            if len(data) == count:
                return data
            if time.monotonic() + pause > deadline:
                raise SerialProtocolError(
                    f"{self.name} on {self.port_name}: asked {asked} times for {what}, got "
                    f"{len(data)} of {count} bytes within {self.reply_deadline_s:g} s; check "
                    "the baud rate, the cable and that the port belongs to this controller")
            self.late_replies += 1
            log.debug("%s: %s late (%d of %d bytes), asking again in %.2f s", self.name, what,
                      len(data), count, pause)
            time.sleep(pause)  # what comes late meanwhile is dropped before the next asking
            pause = min(2 * pause, 0.5)

    def _drop_input(self) -> None:
        try:
            self._serial.reset_input_buffer()
        except port_errors() as exc:
            raise RobotIOError(f"{self.name} on {self.port_name}: port failed ({exc}); the "
                               "controller may be unplugged or unpowered") from exc

    def _require_open(self) -> None:
        if self._serial is None and not self.dry:
            raise RobotStateError(f"{self.name} on {self.port_name} is closed: make a new "
                                  "driver to use the port again")

    def close(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except port_errors() as exc:
                log.debug("%s: closing %s: %s", self.name, self.port_name, exc)
            self._serial = None
