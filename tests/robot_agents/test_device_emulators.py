"""Device emulators: protocols byte for byte, and ``evofleet emulate`` round trips over a pty."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import cv2
import numpy as np
import pytest
import serial

from robot_agents import MaestroProtocol, ServoBank, SSC32Protocol, VirtualClock, find_board

WORLD_TEXT = """format 1
image 320 240
base 160 228
links 70 55 40
target 231.4 80.2 5
start 30 30 30
obstacle 95 150 125 185
"""


class EmulatorProcess:
    """``python -m evofleet._cmd_emulate`` as a child process, killed by pid when done."""

    def __init__(self, device: str, world: Path, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "evofleet._cmd_emulate", device, "--world", str(world),
             "--fps", "20", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.info: dict[str, str] = {}
        lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=_pump, args=(self.proc.stdout, lines), daemon=True).start()
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=deadline - time.monotonic()).strip()
            except queue.Empty:
                break
            if line == "ready":
                return
            if not line:
                break
            key, value = line.split(" ", 1)
            self.info[key] = value
        self.close()
        raise RuntimeError(f"the emulator did not start: {self.info}")

    def close(self) -> int | None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        if self.proc.stderr is not None:
            self.proc.stderr.close()
        return self.proc.returncode

    def port(self) -> serial.Serial:
        return serial.Serial(self.info["serial"], 115200, timeout=0.5)

    def truth(self) -> dict[str, object]:
        url = self.info["camera"].replace("camera.mjpg", "truth.json")
        with urllib.request.urlopen(url, timeout=5) as reply:
            return dict(json.loads(reply.read()))


def ask_until(port: serial.Serial, query: bytes, answer: bytes, timeout: float = 10.0) -> None:
    """Send ``query`` until the device replies ``answer`` (a move in real time has ended)."""
    deadline = time.monotonic() + timeout
    while True:
        port.write(query)
        reply = port.read(len(answer))
        if reply == answer:
            return
        assert time.monotonic() < deadline, f"{query!r} still answered {reply!r}"
        time.sleep(0.02)


def _pump(stream: IO[str] | None, lines: queue.Queue[str]) -> None:
    if stream is None:
        return
    for line in stream:
        lines.put(line)
    lines.put("")


@pytest.fixture(scope="module")
def world_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("worlds") / "test.world"
    path.write_text(WORLD_TEXT)
    return path


@pytest.fixture(scope="module")
def ssc32(world_file: Path) -> Iterator[EmulatorProcess]:
    emulator = EmulatorProcess("ssc32", world_file, "--seed", "3")
    yield emulator
    emulator.close()


@pytest.fixture(scope="module")
def maestro(world_file: Path) -> Iterator[EmulatorProcess]:
    emulator = EmulatorProcess("maestro", world_file, "--noise", "0")
    yield emulator
    emulator.close()


# -- the protocols in-process, on a virtual clock ------------------------------------------------


def test_ssc32_protocol_group_moves_queries_and_stop() -> None:
    clock = VirtualClock()
    device = SSC32Protocol(ServoBank(32, clock))
    assert device.feed(b"VER\r") == b"SSC32-V2.50USB\r"
    assert device.feed(b"Q\r") == b"."
    assert device.feed(b"QP 0\r") == bytes([0])  # no pulses yet
    device.feed(b"#0 P1500 #1 P1600\r")  # first pulses: the servos jump there
    assert device.feed(b"QP0QP1\r") == bytes([150, 160])
    device.feed(b"#0P1700#1P1400T1000\r")
    assert device.feed(b"Q\r") == b"+"
    clock.sleep(0.5)
    assert device.feed(b"QP0 QP1\r") == bytes([160, 150])
    device.feed(b"STOP 0\r")
    clock.sleep(0.25)
    assert device.feed(b"QP0QP1\r") == bytes([160, 145])  # 0 stopped, 1 went on
    assert device.feed(b"Q\r") == b"+"  # the group's time is not over yet
    clock.sleep(0.3)
    assert device.feed(b"Q\r") == b"."
    assert device.feed(b"QP1\r") == bytes([140])


def test_ssc32_protocol_speed_escape_and_pulses_off() -> None:
    clock = VirtualClock()
    bank = ServoBank(32, clock)
    device = SSC32Protocol(bank)
    device.feed(b"#4P1000\r")
    device.feed(b"#4P2000S500\r")  # 1000 us at 500 us/s: 2 s
    clock.sleep(1.0)
    assert bank.pulse(4) == pytest.approx(1500.0)
    device.feed(b"#4P900" + b"\x1b" + b"\r")  # cancelled while typed
    assert bank.target(4) == 2000.0
    device.feed(b"#4P0\r")
    assert device.feed(b"QP4\r") == bytes([0])
    device.feed(b"#4P3000\r")  # clamped to the 2500 us maximum
    assert bank.pulse(4) == 2500.0
    assert device.feed(b"#4X1500\r") == b""  # malformed: ignored
    assert bank.pulse(4) == 2500.0


def test_maestro_protocol_targets_speeds_and_queries() -> None:
    clock = VirtualClock()
    device = MaestroProtocol(ServoBank(24, clock))
    assert device.feed(bytes([0x84, 0x02, 0x70, 0x2E])) == b""  # 1500 us on channel 2
    assert device.feed(bytes([0x90, 0x02])) == bytes([0x70, 0x17])  # 6000 quarter-us
    device.feed(bytes([0x87, 0x02, 0x0A, 0x00]))  # 10 quarter-us per 10 ms = 250 us/s
    device.feed(bytes([0x84, 0x02, 0x40, 0x3E]))  # 2000 us: 2 s away
    assert device.feed(bytes([0x93])) == b"\x01"
    clock.sleep(1.0)
    position = device.feed(bytes([0x90, 0x02]))
    assert position[0] | position[1] << 8 == 7000
    clock.sleep(1.0)
    assert device.feed(bytes([0x93])) == b"\x00"
    device.feed(bytes([0x9F, 0x02, 0x00, 0x70, 0x2E, 0x40, 0x1F]))  # channels 0 and 1
    assert device.feed(bytes([0x90, 0x00, 0x90, 0x01])) == bytes([0x70, 0x17, 0xC0, 0x0F])
    device.feed(bytes([0xA2]))  # go home: pulses off
    assert device.feed(bytes([0x90, 0x00])) == b"\x00\x00"


def test_maestro_protocol_errors_and_pololu_addressing() -> None:
    device = MaestroProtocol(ServoBank(24, VirtualClock()))
    assert device.feed(bytes([0xA1])) == b"\x00\x00"
    device.feed(bytes([0x05]))  # a data byte without a command
    assert device.feed(bytes([0xA1])) == bytes([0x10, 0x00])  # bit 4: protocol error
    assert device.feed(bytes([0xA1])) == b"\x00\x00"  # reading cleared it
    device.feed(bytes([0x84, 0x02, 0x70]) + bytes([0x93]))  # cut short by a new command
    assert device.feed(bytes([0xA1])) == bytes([0x10, 0x00])
    device.feed(bytes([0x84, 30, 0x70, 0x2E]))  # no channel 30 on a 24-channel Maestro
    assert device.feed(bytes([0xA1])) == bytes([0x10, 0x00])
    device.feed(bytes([0xAA, 12, 0x04, 0x01, 0x70, 0x2E]))  # Pololu protocol, this device
    assert device.feed(bytes([0xAA, 12, 0x10, 0x01])) == bytes([0x70, 0x17])
    assert device.feed(bytes([0xAA, 13, 0x10, 0x01])) == b""  # another device's command


# -- evofleet emulate over a pseudo-terminal and HTTP ---------------------------------------------


def test_emulator_announces_a_serial_path_and_loopback_urls(ssc32: EmulatorProcess) -> None:
    assert os.path.exists(ssc32.info["serial"])
    assert ssc32.info["camera"].startswith("http://127.0.0.1:")
    assert ssc32.info["camera"].endswith("/camera.mjpg")
    assert ssc32.info["calibration"].endswith("/calibration.mjpg")


def test_ssc32_round_trip_over_the_pty(ssc32: EmulatorProcess) -> None:
    with ssc32.port() as port:
        port.write(b"VER\r")
        assert port.read_until(b"\r").startswith(b"SSC32")
        port.write(b"#0P1500#1P1600#2P1400\r")
        port.write(b"QP0 QP1 QP2\r")
        assert list(port.read(3)) == [150, 160, 140]
        port.write(b"#0P1700#1P1500T400\r")
        port.write(b"Q\r")
        assert port.read(1) == b"+"
        ask_until(port, b"Q\r", b".")  # the 400 ms move ends
        port.write(b"QP0 QP1\r")
        assert list(port.read(2)) == [170, 150]
    assert ssc32.truth()["config"] == [36, 30, 27]


def test_ssc32_keeps_serving_after_the_client_closes(ssc32: EmulatorProcess) -> None:
    for _ in range(2):
        with ssc32.port() as port:
            port.write(b"Q\r")
            assert port.read(1) == b"."


def test_camera_stream_opens_with_video_capture(ssc32: EmulatorProcess) -> None:
    capture = cv2.VideoCapture(ssc32.info["camera"])
    try:
        assert capture.isOpened()
        ok, frame = capture.read()
        assert ok and frame.shape == (240, 320, 3)
    finally:
        capture.release()
    with urllib.request.urlopen(ssc32.info["camera"].replace(".mjpg", ".jpg"), timeout=5) as r:
        snapshot = cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_COLOR)
    assert snapshot is not None and snapshot.shape == (240, 320, 3)


def test_calibration_stream_shows_the_chessboard(ssc32: EmulatorProcess) -> None:
    capture = cv2.VideoCapture(ssc32.info["calibration"])
    try:
        found = 0
        for _ in range(4):
            ok, frame = capture.read()
            found += ok and find_board(frame) is not None
        assert found >= 3
    finally:
        capture.release()


def test_maestro_round_trip_over_the_pty(maestro: EmulatorProcess) -> None:
    with maestro.port() as port:
        port.write(bytes([0x84, 0x02, 0x70, 0x2E]))
        port.write(bytes([0x90, 0x02]))
        assert port.read(2) == bytes([0x70, 0x17])
        port.write(bytes([0x87, 0x02, 0x28, 0x00]))  # 1000 us/s
        port.write(bytes([0x84, 0x02, 0x40, 0x1F]))  # to 1000 us: half a second
        port.write(bytes([0x93]))
        assert port.read(1) == b"\x01"
        ask_until(port, bytes([0x93]), b"\x00")  # the half-second move ends
        port.write(bytes([0x12, 0xA1]))  # a stray data byte, then get errors
        assert port.read(2) == bytes([0x10, 0x00])


def test_sigterm_stops_the_emulator_cleanly(world_file: Path) -> None:
    emulator = EmulatorProcess("ssc32", world_file)
    path = emulator.info["serial"]
    assert emulator.close() == 0
    assert not os.path.exists(path) or not _answers(path)


def _answers(path: str) -> bool:
    try:
        with serial.Serial(path, 115200, timeout=0.2) as port:
            port.write(b"Q\r")
            return bool(port.read(1))
    except (serial.SerialException, OSError):
        return False


def test_a_missing_world_is_refused(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, "-m", "evofleet._cmd_emulate", "ssc32", "--world",
                             str(tmp_path / "none.world")], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert "cannot read" in result.stderr
