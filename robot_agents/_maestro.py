"""Pololu Maestro servo controller, compact serial protocol (Maestro user's guide, 5.e).

Every command is a command byte (>= 0x80) followed by 7-bit data bytes. Targets and positions
are in quarter-microseconds, sent low 7 bits first:

* ``0x84 ch lo hi`` set target (1500 us on channel 2: ``84 02 70 2E``); target 0 stops pulses;
* ``0x87 ch lo hi`` set speed, in 0.25 us per 10 ms (0 = no limit);
* ``0x89 ch lo hi`` set acceleration;
* ``0x90 ch`` get position: two bytes, little endian, quarter-us;
* ``0x93`` get moving state: one byte, 0x00 when no servo moves, 0x01 otherwise;
* ``0xA1`` get errors: two bytes, little endian, the error bits (reading clears them);
* ``0xA2`` go home.

With ``device=<n>`` the driver speaks the Pololu protocol instead (``0xAA n cmd&0x7F ...``),
for several controllers on one line. The Maestro only knows the pulses it sends: "moving"
means its speed-limited ramp is unfinished, so moves are sent with a speed that makes every
joint's ramp last the move's duration. The channel range the Maestro accepts is set in the
Maestro Control Center (992..2000 us by default); widen it to the joints' limits there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ._errors import SerialProtocolError
from ._serial_base import REPLY_DEADLINE_S, SerialServoDriver
from ._servo_map import ServoMap

__all__ = [
    "MAESTRO_ERRORS",
    "Maestro",
    "maestro_get_errors",
    "maestro_get_moving_state",
    "maestro_get_position",
    "maestro_set_acceleration",
    "maestro_set_speed",
    "maestro_set_target",
]

SET_TARGET = 0x84
SET_SPEED = 0x87
SET_ACCELERATION = 0x89
GET_POSITION = 0x90
GET_MOVING_STATE = 0x93
GET_ERRORS = 0xA1
GO_HOME = 0xA2
POLOLU_START = 0xAA

MAESTRO_ERRORS = {
    0: "serial signal error (baud rate or noise)",
    1: "serial overrun error",
    2: "serial receive buffer full",
    3: "serial CRC error",
    4: "serial protocol error (malformed command)",
    5: "serial timeout error",
    6: "script stack error",
    7: "script call stack error",
    8: "script program counter error",
}
"""Meaning of each bit of the get-errors answer."""


def _with_value(command: int, channel: int, value: int) -> bytes:
    if not 0 <= channel < 128:
        raise ValueError(f"Maestro channel is 0..127, got {channel}")
    if not 0 <= value < 1 << 14:
        raise ValueError(f"Maestro values are 14-bit (0..16383), got {value}")
    return bytes([command, channel, value & 0x7F, (value >> 7) & 0x7F])


def maestro_set_target(channel: int, quarter_us: int) -> bytes:
    """``0x84 ch lo hi``: target in quarter-microseconds."""
    return _with_value(SET_TARGET, channel, quarter_us)


def maestro_set_speed(channel: int, speed: int) -> bytes:
    """``0x87 ch lo hi``: speed limit in 0.25 us per 10 ms."""
    return _with_value(SET_SPEED, channel, speed)


def maestro_set_acceleration(channel: int, acceleration: int) -> bytes:
    """``0x89 ch lo hi``: acceleration limit in 0.25 us per 10 ms per 80 ms."""
    return _with_value(SET_ACCELERATION, channel, acceleration)


def maestro_get_position(channel: int) -> bytes:
    """``0x90 ch``: answered by two bytes, little endian, quarter-us."""
    if not 0 <= channel < 128:
        raise ValueError(f"Maestro channel is 0..127, got {channel}")
    return bytes([GET_POSITION, channel])


def maestro_get_moving_state() -> bytes:
    """``0x93``: answered by 0x00 (no servo moving) or 0x01."""
    return bytes([GET_MOVING_STATE])


def maestro_get_errors() -> bytes:
    """``0xA1``: answered by two bytes of error bits, little endian."""
    return bytes([GET_ERRORS])


def to_pololu(command: bytes, device: int) -> bytes:
    """The same command in the Pololu protocol, addressed to ``device``."""
    if not 0 <= device < 128:
        raise ValueError(f"Pololu device numbers are 0..127, got {device}")
    return bytes([POLOLU_START, device, command[0] & 0x7F]) + command[1:]


def speed_for(delta_us: float, seconds: float) -> int:
    """Maestro speed (0.25 us / 10 ms) that covers ``delta_us`` in ``seconds`` or a little more;
    rounded down so that the move is never faster than asked (a rate limit holds), at least 1
    (0 would mean no limit)."""
    if seconds <= 0:
        return 0
    return max(1, math.floor(abs(delta_us) * 4.0 / (seconds * 100.0) + 1e-9))


class Maestro(SerialServoDriver):
    """A Pololu Maestro on its command port, or dry (``dry=True``: log commands, no port)."""

    name = "Maestro"
    default_baudrate = 115200

    def __init__(self, port: str | None = None, servo_map: ServoMap | None = None, *,
                 baudrate: int | None = None, read_timeout_s: float = 0.25,
                 write_timeout_s: float = 2.0, dry: bool = False,
                 device: int | None = None, exclusive: bool = False,
                 reply_deadline_s: float = REPLY_DEADLINE_S) -> None:
        super().__init__(port, servo_map, baudrate=baudrate, read_timeout_s=read_timeout_s,
                         write_timeout_s=write_timeout_s, dry=dry, exclusive=exclusive,
                         reply_deadline_s=reply_deadline_s)
        self.device = device
        self._dry_quarters = [0] * len(self.servo_map.joints)  # no pulses yet

    def _frame(self, command: bytes) -> bytes:
        return command if self.device is None else to_pololu(command, self.device)

    def _send_targets(self, pulses: Sequence[float], seconds: float,
                      start: Sequence[float] | None) -> None:
        out = bytearray()
        for joint, (channel, pulse) in enumerate(zip(self.servo_map.channels, pulses,
                                                     strict=True)):
            # Unknown start: assume the joint's full range so that the rate limit still holds.
            j = self.servo_map.joints[joint]
            delta = (pulse - start[joint] if start is not None
                     else max(j.pulses_us) - min(j.pulses_us))
            speed = min(speed_for(delta, seconds), (1 << 14) - 1)
            out += self._frame(maestro_set_speed(channel, speed))
            out += self._frame(maestro_set_target(channel, round(pulse * 4)))
        self._write(bytes(out))
        self._dry_quarters = [round(p * 4) for p in pulses]

    def moving(self) -> bool:
        if self.dry:
            return False
        reply = self._query(self._frame(maestro_get_moving_state()), 1, "the moving state")
        if reply not in (b"\x00", b"\x01"):
            raise SerialProtocolError(f"Maestro on {self.port_name}: moving state answered "
                                      f"{reply!r}, expected 0x00 or 0x01")
        return reply == b"\x01"

    def position_quarters(self, channel: int) -> int:
        """The pulse width channel ``channel`` outputs now, quarter-us (0 = no pulses)."""
        if self.dry:
            joint = self.servo_map.channels.index(channel)
            return self._dry_quarters[joint]
        reply = self._query(self._frame(maestro_get_position(channel)), 2,
                            f"the position of channel {channel}")
        return reply[0] | reply[1] << 8

    def read_pulses(self) -> tuple[float, ...]:
        return tuple(self.position_quarters(c) / 4.0 for c in self.servo_map.channels)

    def errors(self) -> int:
        """The error bits (see MAESTRO_ERRORS); reading clears them on the device."""
        if self.dry:
            return 0
        reply = self._query(self._frame(maestro_get_errors()), 2, "the error bits")
        return reply[0] | reply[1] << 8

    @staticmethod
    def describe_errors(bits: int) -> list[str]:
        """Names of the set error bits."""
        return [text for bit, text in MAESTRO_ERRORS.items() if bits & (1 << bit)]

    def _halt(self) -> None:
        # Setting each target to the position output now ends the speed-limited ramp there.
        out = bytearray()
        for channel in self.servo_map.channels:
            here = self.position_quarters(channel)
            if here:
                out += self._frame(maestro_set_target(channel, here))
        if out:
            self._write(bytes(out))
