"""Lynxmotion SSC-32 / SSC-32U servo controller, ASCII protocol (SSC-32U user guide).

Commands end with a carriage return; the controller ignores spaces. The ones used here:

* group move ``#<ch>P<pw>...T<ms>\\r``, e.g. ``#0P1500#1P1600#2P1400T500\\r``: every servo of
  the group arrives after ``T`` milliseconds (``S<us/s>`` after a pulse sets one servo's speed);
* ``Q\\r`` movement status: one byte, ``.`` when the move is done, ``+`` while it runs;
* ``QP<ch>\\r`` pulse width: one binary byte per queried servo, the pulse width / 10 us;
* ``STOP <ch>\\r`` (SSC-32U) stops one servo where it is; ``ESC`` (0x1B) cancels a command
  still being typed;
* ``VER\\r`` firmware version, a text line.

The baud rate must match the board (SSC-32U: set with its button, 9600 by default;
SSC-32: jumpers). Older SSC-32 boards have no ``STOP``: give ``stop_command=False`` and a stop
re-sends the positions read back with ``QP`` instead.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from ._errors import SerialProtocolError
from ._serial_base import REPLY_DEADLINE_S, SerialServoDriver
from ._servo_map import ServoMap

__all__ = ["SSC32", "ssc32_group_move", "ssc32_query_pulses", "ssc32_stop"]

QUERY_MOVEMENT = b"Q\r"
VERSION = b"VER\r"
ESCAPE = b"\x1b"
MAX_TIME_MS = 65535


def ssc32_group_move(targets: Iterable[tuple[int, float]], time_ms: int | None = None) -> bytes:
    """``#<ch>P<pw>...T<ms>\\r`` for ``(channel, pulse us)`` pairs; pulses are rounded to 1 us."""
    parts = [f"#{channel}P{round(pulse)}" for channel, pulse in targets]
    if not parts:
        raise ValueError("a group move needs at least one servo")
    if time_ms is not None:
        if not 0 <= time_ms <= MAX_TIME_MS:
            raise ValueError(f"SSC-32 move time is 0..{MAX_TIME_MS} ms, got {time_ms}")
        parts.append(f"T{time_ms}")
    return ("".join(parts) + "\r").encode("ascii")


def ssc32_query_pulses(channels: Sequence[int]) -> bytes:
    """``QP<ch>`` for each channel in one command; the answer is one byte per channel."""
    return (" ".join(f"QP{c}" for c in channels) + "\r").encode("ascii")


def ssc32_stop(channels: Sequence[int]) -> bytes:
    """``STOP <ch>\\r`` for each channel."""
    return b"".join(f"STOP {c}\r".encode("ascii") for c in channels)


class SSC32(SerialServoDriver):
    """An SSC-32 or SSC-32U on a serial port, or dry (``dry=True``: log commands, no port)."""

    name = "SSC-32"

    def __init__(self, port: str | None = None, servo_map: ServoMap | None = None, *,
                 baudrate: int | None = None, read_timeout_s: float = 0.25,
                 write_timeout_s: float = 2.0, dry: bool = False,
                 stop_command: bool = True, exclusive: bool = False,
                 reply_deadline_s: float = REPLY_DEADLINE_S) -> None:
        super().__init__(port, servo_map, baudrate=baudrate, read_timeout_s=read_timeout_s,
                         write_timeout_s=write_timeout_s, dry=dry, exclusive=exclusive,
                         reply_deadline_s=reply_deadline_s)
        self.stop_command = stop_command
        self._dry_pulses: tuple[float, ...] = (0.0,) * len(self.servo_map.joints)  # no pulses yet

    def _send_targets(self, pulses: Sequence[float], seconds: float,
                      start: Sequence[float] | None) -> None:
        time_ms = min(MAX_TIME_MS, round(seconds * 1000.0))
        self._write(ssc32_group_move(zip(self.servo_map.channels, pulses, strict=True), time_ms))
        self._dry_pulses = tuple(float(round(p)) for p in pulses)

    def moving(self) -> bool:
        if self.dry:
            return False
        reply = self._query(QUERY_MOVEMENT, 1, "the movement status (Q)")
        if reply == b".":
            return False
        if reply == b"+":
            return True
        raise SerialProtocolError(f"SSC-32 on {self.port_name}: Q answered {reply!r}, expected "
                                  "'.' or '+'; is this port an SSC-32?")

    def read_pulses(self) -> tuple[float, ...]:
        if self.dry:
            return self._dry_pulses
        channels = self.servo_map.channels
        reply = self._query(ssc32_query_pulses(channels), len(channels), "pulse widths (QP)")
        return tuple(10.0 * b for b in reply)

    def version(self) -> str:
        """The firmware version line (``VER``)."""
        if self.dry:
            return "dry"
        self._query(VERSION, 0, "the version")
        line: bytes = self._serial.read_until(b"\r")
        if not line.endswith(b"\r"):
            raise SerialProtocolError(f"SSC-32 on {self.port_name}: no version line within "
                                      f"{self.read_timeout_s} s")
        return line.decode("ascii", "replace").strip()

    def _halt(self) -> None:
        channels = self.servo_map.channels
        self._write(ESCAPE)
        if self.stop_command:
            self._write(ssc32_stop(channels))
            return
        held = self.read_pulses()
        self._write(ssc32_group_move(zip(channels, held, strict=True)))
