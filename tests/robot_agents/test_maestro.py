"""Maestro driver: compact-protocol bytes against the Maestro user's guide, dry mode, stop."""

from __future__ import annotations

import pytest

from robot_agents import Maestro, ServoMap
from robot_agents._maestro import (
    maestro_get_errors,
    maestro_get_moving_state,
    maestro_get_position,
    maestro_set_acceleration,
    maestro_set_speed,
    maestro_set_target,
    speed_for,
    to_pololu,
)


def test_set_target_in_quarter_microseconds() -> None:
    assert maestro_set_target(2, 1500 * 4) == bytes([0x84, 0x02, 0x70, 0x2E])
    assert maestro_set_target(0, 0) == bytes([0x84, 0x00, 0x00, 0x00])  # pulses off


def test_speed_acceleration_and_queries() -> None:
    assert maestro_set_speed(5, 140) == bytes([0x87, 0x05, 0x0C, 0x01])
    assert maestro_set_acceleration(4, 4) == bytes([0x89, 0x04, 0x04, 0x00])
    assert maestro_get_position(2) == bytes([0x90, 0x02])
    assert maestro_get_moving_state() == bytes([0x93])
    assert maestro_get_errors() == bytes([0xA1])


def test_pololu_protocol_addresses_a_device() -> None:
    command = maestro_set_target(2, 6000)
    assert to_pololu(command, 12) == bytes([0xAA, 0x0C, 0x04, 0x02, 0x70, 0x2E])


@pytest.mark.parametrize(("channel", "value"), [(128, 0), (0, 1 << 14), (-1, 0)])
def test_values_outside_seven_bit_data_are_refused(channel: int, value: int) -> None:
    with pytest.raises(ValueError):
        maestro_set_target(channel, value)


def test_speed_covers_the_move_in_its_duration() -> None:
    # 100 us in 0.5 s: 400 quarter-us in 50 periods of 10 ms -> 8 per period.
    assert speed_for(100.0, 0.5) == 8
    assert speed_for(100.0, 0.6) == 6  # 6.67 rounded down: never faster than asked
    assert speed_for(1.0, 10.0) == 1  # never 0, which would mean unlimited
    assert speed_for(100.0, 0.0) == 0


def test_dry_move_sets_speed_then_target_per_joint() -> None:
    driver = Maestro(dry=True)
    driver.move((30, 30, 30), 1.0)
    driver.move((30, 33, 27), 0.5)
    sent = driver.history[-1]
    expected = b"".join([
        maestro_set_speed(0, 1), maestro_set_target(0, 6000),  # joint 0 does not move
        maestro_set_speed(1, 8), maestro_set_target(1, 6400),
        maestro_set_speed(2, 8), maestro_set_target(2, 5600),
    ])
    assert sent == expected
    assert driver.read_pulses() == (1500.0, 1600.0, 1400.0)
    assert not driver.moving()
    assert driver.errors() == 0


def test_dry_pololu_device_frames_every_command() -> None:
    driver = Maestro(dry=True, device=12, servo_map=ServoMap.default((3, 4, 5)))
    driver.move((30, 30, 30), 1.0)
    sent = driver.history[-1]
    assert sent[:3] == bytes([0xAA, 12, 0x07])  # set speed, Pololu form
    assert bytes([0xAA, 12, 0x04, 3, 0x70, 0x2E]) in sent


def test_stop_sets_each_target_to_where_it_is() -> None:
    driver = Maestro(dry=True)
    driver.move((30, 31, 29), 1.0)
    driver.stop()
    quarters = [round(p * 4) for p in driver.read_pulses()]
    assert driver.history[-1] == b"".join(maestro_set_target(c, q)
                                          for c, q in zip((0, 1, 2), quarters, strict=True))


def test_error_bits_are_named() -> None:
    assert Maestro.describe_errors(1 << 4) == ["serial protocol error (malformed command)"]
    assert Maestro.describe_errors(0) == []
