"""SSC-32 driver: command bytes against the SSC-32U user guide, the servo map, dry mode, stops."""

from __future__ import annotations

import signal
import threading
import time

import pytest

from robot_agents import (
    SSC32,
    JointLimitError,
    JointServo,
    PtyPort,
    RealClock,
    SerialProtocolError,
    ServoBank,
    ServoMap,
    SSC32Protocol,
    StopGuard,
)
from robot_agents._ssc32 import ssc32_group_move, ssc32_query_pulses, ssc32_stop


def test_group_move_bytes_follow_the_manual() -> None:
    move = ssc32_group_move([(0, 1500), (1, 1600), (2, 1400)], 500)
    assert move == b"#0P1500#1P1600#2P1400T500\r"


def test_group_move_without_time_and_rounding() -> None:
    assert ssc32_group_move([(5, 1499.6)]) == b"#5P1500\r"


@pytest.mark.parametrize("bad", [-1, 65536])
def test_group_move_time_out_of_range(bad: int) -> None:
    with pytest.raises(ValueError, match=r"0\.\.65535"):
        ssc32_group_move([(0, 1500)], bad)


def test_query_and_stop_bytes() -> None:
    assert ssc32_query_pulses([0, 1, 2]) == b"QP0 QP1 QP2\r"
    assert ssc32_stop([0, 31]) == b"STOP 0\rSTOP 31\r"


def test_servo_map_is_centred_and_three_degrees_per_position() -> None:
    servo = JointServo.linear(0)
    assert servo.pulse(30) == pytest.approx(1500.0)
    assert servo.pulse(33) - servo.pulse(30) == pytest.approx(100.0)  # 9 degrees = 100 us
    assert servo.position(servo.pulse(17)) == pytest.approx(17.0)
    reverse = JointServo.linear(0, reverse=True)
    assert reverse.pulse(0) > reverse.pulse(59)
    assert reverse.position(reverse.pulse(12)) == pytest.approx(12.0)


def test_joint_limits_refuse_positions() -> None:
    servo = JointServo.linear(0, min_us=1000.0, max_us=2000.0)
    with pytest.raises(JointLimitError, match="joint limits"):
        servo.pulse(0)
    with pytest.raises(JointLimitError, match=r"0\.\.59"):
        servo.pulse(60)
    with pytest.raises(JointLimitError):
        servo.pulse(1.5)  # type: ignore[arg-type]


def test_servo_map_round_trips_through_plain_data() -> None:
    servo_map = ServoMap((JointServo.linear(3), JointServo.linear(4, reverse=True),
                          JointServo.linear(5, max_rate_us_per_s=500.0)))
    again = ServoMap.from_dict(servo_map.to_dict())
    assert again == servo_map
    assert again.fingerprint() == servo_map.fingerprint()
    assert ServoMap.default().fingerprint() != servo_map.fingerprint()


def test_dry_driver_logs_group_moves_with_the_rate_limited_time() -> None:
    driver = SSC32(dry=True)
    driver.move((30, 30, 30), 0.0)
    # The first move's start is unknown: it takes as long as the full range (59 positions of
    # 100/3 us) at the 2000 us/s rate limit.
    full_range_ms = round(59 * 100 / 3 / 2000 * 1000)
    assert driver.history[-1] == f"#0P1500#1P1500#2P1500T{full_range_ms}\r".encode()
    seconds = driver.move((30, 33, 27), 0.5)
    assert seconds == pytest.approx(0.5)
    assert driver.history[-1] == b"#0P1500#1P1600#2P1400T500\r"
    fast = driver.move((30, 36, 27), 0.0)  # 100 us at 2000 us/s takes at least 50 ms
    assert fast == pytest.approx(0.05)
    assert driver.history[-1].endswith(b"T50\r")
    assert not driver.moving()
    assert driver.read_pulses() == (1500.0, 1700.0, 1400.0)


def test_channels_come_from_the_servo_map() -> None:
    driver = SSC32(dry=True, servo_map=ServoMap.default((7, 8, 9)))
    driver.move((30, 30, 30), 1.0)
    assert driver.history[-1] == b"#7P1500#8P1500#9P1500T1000\r"


def test_stop_cancels_the_typed_command_and_stops_each_channel() -> None:
    driver = SSC32(dry=True)
    driver.stop()
    assert list(driver.history) == [b"\x1b", b"STOP 0\rSTOP 1\rSTOP 2\r"]
    assert driver.stop_attempts == 1 and driver.last_stop_error is None


def test_stop_without_the_stop_command_holds_the_read_back_positions() -> None:
    driver = SSC32(dry=True, stop_command=False)
    driver.move((30, 31, 29), 1.0)
    driver.stop()
    assert driver.history[-1] == b"#0P1500#1P1533#2P1467\r"


def test_context_manager_stops_on_error_and_closes() -> None:
    driver = SSC32(dry=True)
    with pytest.raises(RuntimeError, match="boom"), driver:
        raise RuntimeError("boom")
    assert driver.stop_attempts == 1
    assert b"STOP 0\rSTOP 1\rSTOP 2\r" in driver.history


def test_a_port_is_required_unless_dry() -> None:
    with pytest.raises(ValueError, match="dry=True"):
        SSC32()


def test_stop_guard_stops_on_sigint_then_raises_keyboard_interrupt() -> None:
    driver = SSC32(dry=True)
    before = signal.getsignal(signal.SIGINT)
    guard = driver.guard()
    try:
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        assert driver.stop_attempts == 1
    finally:
        guard.remove()
    assert signal.getsignal(signal.SIGINT) is before


def test_stop_guard_calls_the_previous_handler() -> None:
    seen: list[int] = []
    before = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    stops: list[bool] = []
    try:
        with StopGuard(lambda: stops.append(True)):
            signal.raise_signal(signal.SIGTERM)
        assert seen == [signal.SIGTERM]
        assert len(stops) == 2  # the signal, then leaving the block
    finally:
        signal.signal(signal.SIGTERM, before)


def test_after_a_stop_the_next_move_starts_from_the_read_back_pulses() -> None:
    driver = SSC32(dry=True)
    driver.move((30, 30, 30), 1.0)
    driver.stop()  # the commanded positions are no longer known...
    seconds = driver.move((30, 33, 30), 0.0)
    assert seconds == pytest.approx(100 / 2000)  # ...but the controller's outputs are


class SlowController:
    """An SSC-32 on a pseudo-terminal whose first ``late`` answers come after ``delay_s``
    (a busy controller or host); ``late=-1``: it never answers a status query."""

    def __init__(self, late: int, delay_s: float) -> None:
        self.port = PtyPort()
        self.protocol = SSC32Protocol(ServoBank(32, RealClock()))
        self.late, self.delay_s = late, delay_s
        self.asked = 0
        self.closing = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while not self.closing.is_set():
            data = self.port.read(0.02)
            if not data:
                continue
            reply = self.protocol.feed(data)
            if reply in (b".", b"+"):
                self.asked += 1
                if self.late < 0:
                    continue
                if self.asked <= self.late:
                    time.sleep(self.delay_s)
            if reply:
                self.port.write(reply)

    def close(self) -> None:
        self.closing.set()
        self.thread.join(5)
        self.port.close()


def test_a_late_status_byte_is_asked_again_within_the_deadline() -> None:
    controller = SlowController(late=1, delay_s=0.4)  # longer than the 0.25 s read timeout
    driver = SSC32(controller.port.path)
    try:
        assert driver.moving() is False  # asked again: the late answer or the next one
        assert driver.late_replies == 1 and controller.asked == 2
        assert driver.moving() is False and driver.late_replies == 1  # on time again
    finally:
        driver.close()
        controller.close()


def test_a_controller_that_never_answers_is_declared_gone_at_the_deadline() -> None:
    controller = SlowController(late=-1, delay_s=0.0)
    driver = SSC32(controller.port.path, reply_deadline_s=0.8)
    try:
        started = time.monotonic()
        with pytest.raises(SerialProtocolError, match=r"asked [3-9] times for the movement "
                           r"status \(Q\), got 0 of 1 bytes within 0.8 s"):
            driver.moving()
        assert 0.8 <= time.monotonic() - started < 2.0
    finally:
        driver.close()
        controller.close()
