"""Spaceball driver and emulator: scripted transport with a fake clock, then real ptys.

* driver logic on an in-memory scripted ball and an explicit clock (exact
  transcripts, timeouts, keep-alive, stale vs resting, loss and reconnection);
* the published vectors written into a raw pty and read by the driver;
* the emulator's replies byte for byte;
* driver against the emulator over a pty for every model: initialisation,
  detection, motion, buttons, throttle, reset, unplug and replug.

Every wait is bounded; nothing here depends on how fast the machine is beyond
generous deadlines.
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import termios
import time
import tty
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import serial

from robocrane.devices.interfaces import OperatorInputDevice
from robocrane.devices.spaceball import (
    DriverTimings,
    Event,
    OperatorInput,
    SpaceballConfig,
    SpaceballDriver,
    SpaceballError,
    SpaceballParser,
)
from robocrane.devices.spaceball_emulator import SpaceballEmulator, encode_packet, main

BANNER_2003 = (
    b"\x11\r@1 Spaceball alive and well after a poweron reset.\r"
    b"@2 Firmware version 2.02 created on 11-Jun-1991.\r"
)
SOFT_RESET_2003 = (
    b"@1 Spaceball alive and well after a software reset.\r"
    b"@2 Firmware version 2.02 created on 11-Jun-1991.\r"
)
IDENTITY = {"permutation": (0, 1, 2, 3, 4, 5), "signs": (1.0,) * 6, "dead_zone": 0.0}
FAST = DriverTimings(
    open_settle_s=0.0,
    banner_wait_s=0.2,
    reset_wait_s=1.0,
    line_wait_s=0.3,
    reconnect_interval_s=0.05,
)

# --------------------------------------------------------------------------- scripted transport

REPLIES_2003: dict[bytes, bytes] = {
    b"@RESET": SOFT_RESET_2003,
    b"hm": b"Hm2003B\r",
    b"CB": b"CB@\r",
    b"P@r@r": b"P@r@r\r",
    b"NT": b"NT\r",
    b"FT?": b"FT?\r",
    b"FR?": b"FR?\r",
    b"MSSV": b"MSSV\r",
    b"k": b"K@@\r",
    b"%": b"%\r",
}
REPLIES_4000: dict[bytes, bytes] = {
    b"@RESET": b"@1 Spaceball is alive and well after a software reset.\r"
    b"@2 Firmware version 2.42 created on 24-Oct-1997.\r",
    b"hm": b"HvFirmware version 2.42 created on 24-Oct-1997\r",
    b'"': b'"1 Spaceball 4000 FLX\r"2 B:12 R PnP:0 Az:0 Sns:S 2710 32\r'
    b'"3 V2.42 created on Oct-24-1997\r"4 Copyright(C) 1997 Spacetec IMC Corporation\r',
    b"YS": b"YS\r",
    b"M": b"M\r" + encode_packet(b"D", bytes(14)),
    b"k": b".\x60\x40\r",
    b"%": b"%\r",
}


class ScriptedBall:
    """An in-memory serial port whose device answers commands from a table."""

    def __init__(self, replies: dict[bytes, bytes], pending: bytes = b"") -> None:
        self.replies = dict(replies)
        self.rx = bytearray(pending)
        self.written = bytearray()
        self.commands: list[bytes] = []
        self._cmd = bytearray()
        self.fail_read = False
        self.fail_write: type[Exception] | None = None
        self.closed = False

    def read(self, size: int = 1) -> bytes:
        if self.fail_read:
            raise serial.SerialException("read failed: [Errno 5] Input/output error")
        out = bytes(self.rx[:size])
        del self.rx[:size]
        return out

    def write(self, data: bytes) -> int:
        if self.fail_write is not None:
            raise self.fail_write("write failed")
        self.written += data
        for b in data:
            if b == 0x0D:
                cmd = bytes(self._cmd)
                self._cmd.clear()
                if cmd:
                    self.commands.append(cmd)
                    self.rx += self.replies.get(cmd, b"")
            else:
                self._cmd.append(b)
        return len(data)

    def close(self) -> None:
        self.closed = True


class Ports:
    """A serial factory handing out scripted balls (or failing while 'unplugged')."""

    def __init__(self, *balls: ScriptedBall) -> None:
        self.balls = list(balls)
        self.opened: list[ScriptedBall] = []
        self.attempts = 0

    def __call__(self, port: str) -> Any:
        self.attempts += 1
        if not self.balls:
            raise serial.SerialException(f"could not open port {port}: No such file")
        ball = self.balls.pop(0)
        self.opened.append(ball)
        return ball


def drive(d: SpaceballDriver, t0: float, t1: float, dt: float = 0.01) -> OperatorInput:
    """Poll at fake times t0, t0+dt, ... up to t1; return the last input."""
    t = t0
    inp = d.poll(t)
    while t < t1 - 1e-9:
        t = min(t + dt, t1)
        inp = d.poll(t)
    return inp


def make(replies: dict[bytes, bytes], pending: bytes = b"", **cfg: Any) -> Any:
    ball = ScriptedBall(replies, pending)
    ports = Ports(ball)
    d = SpaceballDriver("scripted", SpaceballConfig(**cfg), serial_factory=ports)
    return d, ball, ports


INIT_2003 = b"\r@RESET\rhm\rCB\rP@r@r\rNT\rFT?\rFR?\rMSSV\rk\r"


def test_init_2003_after_reset_exact_transcript() -> None:
    d, ball, _ = make(REPLIES_2003)
    inp = drive(d, 0.0, 2.49)
    assert ball.written == b"" and inp.stale  # waits for a banner first
    inp = drive(d, 2.49, 2.6)
    assert bytes(ball.written) == INIT_2003
    assert (d.state, d.model, d.family, d.firmware) == ("running", "2003B", "2003", "2.02")
    assert not inp.stale and inp.buttons == frozenset()
    np.testing.assert_array_equal(inp.axes, np.zeros(6))
    kinds = [n.kind for n in d.notices]
    assert kinds == ["connected", "reset", "initialised"]


def test_power_up_banner_is_used_without_reset() -> None:
    d, ball, _ = make(REPLIES_2003, pending=BANNER_2003)
    drive(d, 0.0, 0.2)
    assert bytes(ball.written) == INIT_2003[len(b"\r@RESET\r") :]
    assert d.state == "running" and d.resets == 1


def test_init_4000_descriptor_and_handedness() -> None:
    d, ball, _ = make(REPLIES_4000)
    drive(d, 0.0, 2.7)
    assert bytes(ball.written) == b'\r@RESET\rhm\r"\rYS\rM\rk\r'
    assert (d.state, d.model, d.family, d.handedness) == ("running", "4000FLX", "4000FLX", "right")
    assert d.firmware == "2.42"


def test_model_override_skips_detection() -> None:
    d, ball, _ = make(REPLIES_2003, pending=BANNER_2003, model="3003")
    drive(d, 0.0, 0.2)
    assert b"hm" not in ball.commands
    assert ball.commands[0] == b"CB" and d.family == "3003" and d.state == "running"


def test_no_hm_reply_falls_back_to_firmware_guess() -> None:
    replies = {k: v for k, v in REPLIES_2003.items() if k != b"hm"}
    banner = BANNER_2003.replace(b"2.02", b"2.63")
    d, ball, _ = make(replies, pending=banner)
    drive(d, 0.0, 1.5)
    assert d.model is None and d.firmware == "2.63" and d.family == "3003"
    assert d.state == "running" and ball.commands[:2] == [b"hm", b"CB"]


def test_rejected_and_unanswered_commands_do_not_stop_init() -> None:
    replies = dict(REPLIES_2003)
    replies[b"CB"] = b"?CB\r"
    del replies[b"NT"]
    d, ball, _ = make(replies, pending=BANNER_2003)
    drive(d, 0.0, 2.0)
    assert d.state == "running"
    kinds = [n.kind for n in d.notices]
    assert "rejected" in kinds and "no_reply" in kinds
    init = [c for c in ball.commands if c != b"%"]
    assert init == [c for c in INIT_2003.split(b"\r") if c and c != b"@RESET"]


def test_silent_port_keeps_resetting_and_stays_stale() -> None:
    d, ball, _ = make({})
    inp = drive(d, 0.0, 12.0, dt=0.05)
    assert inp.stale and d.state == "reset"
    assert ball.commands.count(b"@RESET") == 4  # at 2.5, 5.5, 8.5, 11.5 s
    assert any(n.kind == "no_answer" for n in d.notices)


def test_resting_ball_is_not_stale_thanks_to_keepalive() -> None:
    d, ball, _ = make(REPLIES_2003, pending=BANNER_2003, timeout_s=0.3)
    drive(d, 0.0, 0.2)
    assert d.state == "running"
    for t in np.arange(0.2, 5.0, 0.001):  # 1 kHz loop, ball at rest, no D packets
        assert not d.poll(float(t)).stale
    keepalives = ball.commands.count(b"%")
    assert 40 <= keepalives <= 52  # one per timeout/3 of idle line


def test_silent_ball_goes_stale_within_timeout_then_reinitialises() -> None:
    d, ball, _ = make(REPLIES_2003, pending=BANNER_2003, timeout_s=0.3)
    drive(d, 0.0, 1.0)
    ball.replies.clear()  # ball unpowered: nothing answers, port still there
    last_answer = 1.0 - 1e-9
    for t in np.arange(1.0, 1.5, 0.001):
        if d.poll(float(t)).stale:
            break
    assert float(t) - last_answer <= 0.3 + 0.12  # timeout + at most one keep-alive period
    drive(d, float(t), 4.5)
    assert d.state == "reset" and ball.commands[-1] == b"@RESET"
    ball.replies.update(REPLIES_2003)
    assert not drive(d, 4.5, 8.0).stale and d.state == "running"


def test_motion_buttons_and_throttle() -> None:
    replies = {**REPLIES_2003, b"k": b"K@D\r"}  # button 3 held during init: no step
    d, ball, _ = make(replies, pending=BANNER_2003, rate_step=0.25, rate_max=0.5, **IDENTITY)
    inp = drive(d, 0.0, 0.2)
    assert inp.buttons == {3} and d.rate == 0.0
    ball.rx += encode_packet(b"D", bytes.fromhex("0320 0FA0 F060 0000 0320 0000 FCE0"))
    inp = d.poll(0.11)
    np.testing.assert_allclose(inp.axes, [0.5, -0.5, 0, 0.5, 0, -0.5])
    assert not inp.axes.flags.writeable
    for press, rate in ((b"K@@", 0.0), (b"K@D", 0.25), (b"K@@", 0.25), (b"K@D", 0.5)):
        ball.rx += press + b"\r"
        d.poll(0.12)
        assert d.rate == rate
    ball.rx += b"K@@\rK@D\rK@@\rK@B\rK@@\rK@A\r"  # several edges in one read: none lost
    d.poll(0.13)
    assert d.rate == 0.0  # +step (capped), -step, then zero
    ball.rx += b"KQA\r"
    assert d.poll(0.14).buttons == {1, 5, 9}


def test_motion_hold_expires_to_rest_without_going_stale() -> None:
    d, ball, _ = make(REPLIES_2003, pending=BANNER_2003, timeout_s=0.3, **IDENTITY)
    drive(d, 0.0, 0.2)
    ball.rx += encode_packet(b"D", bytes.fromhex("0320 0FA0 0000 0000 0000 0000 0000"))
    assert d.poll(0.2).axes[0] == 0.5
    assert drive(d, 0.2, 0.44).axes[0] == 0.5  # within max period (50 ms) + 0.2 s margin
    inp = drive(d, 0.44, 0.6)
    assert inp.axes[0] == 0.0 and not inp.stale
    assert any(n.kind == "motion_timeout" for n in d.notices)


def test_ball_xoff_holds_output_until_xon_or_guard() -> None:
    d, ball, _ = make(REPLIES_2003)
    drive(d, 0.0, 2.45)
    ball.rx += b"\x13"
    drive(d, 2.45, 2.6)
    assert ball.written == b""  # the reset is due at 2.5 s but XOFF holds it
    ball.rx += b"\x11"
    d.poll(2.61)
    assert ball.written.startswith(b"\r@RESET\r")
    d2, ball2, _ = make(REPLIES_2003)
    drive(d2, 0.0, 2.4)
    ball2.rx += b"\x13"
    drive(d2, 2.4, 3.85)
    assert ball2.written == b""
    drive(d2, 3.85, 4.0)  # XOFF guard of 1.5 s expired
    assert ball2.written.startswith(b"\r@RESET\r")


def test_reset_line_while_running_reinitialises() -> None:
    d, ball, _ = make(REPLIES_2003, pending=BANNER_2003)
    drive(d, 0.0, 0.2)
    ball.rx += b"@1 Spaceball alive and well after a watchdog reset.\r"
    assert d.poll(0.2).stale and d.state == "firmware"
    ball.rx += b"@2 Firmware version 2.02 created on 11-Jun-1991.\r"
    assert not drive(d, 0.2, 0.4).stale
    assert d.state == "running" and ball.commands.count(b"MSSV") == 2 and d.resets == 2
    assert any(n.kind == "reset" and "watchdog" in n.detail for n in d.notices)


def test_read_error_reports_loss_then_reconnects_without_blocking() -> None:
    first = ScriptedBall(REPLIES_2003, BANNER_2003)
    ports = Ports(first)
    d = SpaceballDriver("scripted", SpaceballConfig(), serial_factory=ports)
    drive(d, 0.0, 0.2)
    first.fail_read = True
    inp = d.poll(0.2)
    assert inp.stale and not d.connected and d.link_losses == 1 and first.closed
    assert d.notices[-1].kind == "lost" and "Input/output" in d.notices[-1].detail
    drive(d, 0.2, 2.0)  # port gone: retried at 0.7, 1.2, 1.7 s, one notice only
    assert ports.attempts == 1 + 3
    assert [n.kind for n in d.notices].count("open_failed") == 1
    second = ScriptedBall(REPLIES_2003, BANNER_2003)
    ports.balls.append(second)
    inp = drive(d, 2.0, 2.6)
    assert not inp.stale and d.state == "running" and b"k" in second.commands


def test_write_failures() -> None:
    d, ball, _ = make(REPLIES_2003)
    drive(d, 0.0, 1.0)
    ball.fail_write = serial.SerialTimeoutException
    drive(d, 1.0, 2.6)
    assert d.connected and d.notices[-1].kind == "write_blocked"
    ball.fail_write = serial.SerialException
    ball.rx += BANNER_2003  # triggers hm
    d.poll(2.7)
    assert not d.connected and d.notices[-1].kind == "lost"


def test_dot_packet_upgrades_firmware_242_guess_to_4000() -> None:
    replies = {k: v for k, v in REPLIES_2003.items() if k != b"hm"}
    d, ball, _ = make(replies, pending=BANNER_2003.replace(b"2.02", b"2.42"))
    drive(d, 0.0, 1.5)
    assert d.family == "2003"
    ball.rx += b".\x40\x41\r" + b"K@B\r"
    assert d.poll(1.6).buttons == {1}  # K ignored after '.'
    assert d.family == "4000FLX"


def test_stale_input_has_no_buttons_and_zero_axes() -> None:
    d, ball, _ = make(REPLIES_2003, pending=BANNER_2003, timeout_s=0.3, **IDENTITY)
    drive(d, 0.0, 0.2)
    ball.rx += b"K@A\r" + encode_packet(b"D", bytes.fromhex("0320 0FA0 0000 0000 0000 0000 0000"))
    assert d.poll(0.11).buttons == {1}
    ball.replies.clear()
    inp = drive(d, 0.11, 0.6)
    assert inp.stale and inp.buttons == frozenset() and not inp.axes.any()


def test_driver_is_an_operator_input_device_and_samples_are_cheap() -> None:
    clock = [0.0]
    ball = ScriptedBall(REPLIES_2003, BANNER_2003)
    d = SpaceballDriver(
        "x",
        SpaceballConfig(timeout_s=0.3, **IDENTITY),
        serial_factory=Ports(ball),
        clock=lambda: clock[0],
    )
    assert isinstance(d, OperatorInputDevice)
    for _ in range(20):
        clock[0] += 0.01
        inp = d.read()
    assert d.state == "running" and not inp.stale
    ball.rx += encode_packet(b"D", bytes.fromhex("0320 0FA0 0000 0000 0000 0000 0000"))
    clock[0] += 0.001
    inp = d.read()
    assert inp.t_s == clock[0] and inp.axes[0] == 0.5  # t_s: when the packet came in
    clock[0] += 0.001
    assert d.read() is inp  # nothing new: the same sample, no allocation
    ball.rx += b"K@A\r"
    clock[0] += 0.001
    again = d.read()
    assert again is not inp and again.buttons == {1} and again.axes[0] == 0.5


def test_event_sink_errors_never_escape_poll() -> None:
    def sink(ev: Event) -> None:
        raise RuntimeError("bad hook")

    d = SpaceballDriver(
        "x", serial_factory=Ports(ScriptedBall(REPLIES_2003, BANNER_2003)), event_sink=sink
    )
    assert drive(d, 0.0, 0.2) is not None and d.state == "running"


def test_event_sink_and_status() -> None:
    seen: list[Event] = []
    ball = ScriptedBall(REPLIES_2003, BANNER_2003)
    d = SpaceballDriver("x", serial_factory=Ports(ball), event_sink=seen.append)
    drive(d, 0.0, 0.2)
    assert seen[0].type == "xon" and seen[1].type == "text"
    status = d.status()
    assert status["state"] == "running" and status["model"] == "2003B"
    json.dumps(status)
    d.close()
    assert ball.closed and not d.connected


# --------------------------------------------------------------------------- real ptys


def _vectors() -> list[dict[str, Any]]:
    here = Path(__file__).resolve()
    for c in (
        os.environ.get("SPACEBALL_VECTORS", ""),
        *(str(p / "shared" / "spaceball" / "vectors.json") for p in here.parents),
        "/work/shared/spaceball/vectors.json",
    ):
        if c and Path(c).is_file():
            return list(json.loads(Path(c).read_text())["vectors"])
    raise FileNotFoundError("vectors.json not found (set SPACEBALL_VECTORS)")


VECTORS = _vectors()


def wait_for(
    d: SpaceballDriver, cond: Callable[[OperatorInput], bool], timeout_s: float = 3.0
) -> OperatorInput:
    deadline = time.monotonic() + timeout_s
    while True:
        inp = d.poll()
        if cond(inp):
            return inp
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out; state={d.state} notices={list(d.notices)[-5:]}")
        time.sleep(0.001)


def hold(d: SpaceballDriver, seconds: float) -> list[OperatorInput]:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out.append(d.poll())
        time.sleep(0.001)
    return out


@pytest.fixture
def raw_pty() -> Iterator[tuple[int, str]]:
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    try:
        yield master, os.ttyname(slave)
    finally:
        os.close(master)
        os.close(slave)


def assert_events(d: SpaceballDriver, seen: list[Event], expected: list[Any]) -> None:
    """Poll until the expected number of events arrived (2 s at most), then compare."""
    deadline = time.monotonic() + 2.0
    while len(seen) < len(expected) and time.monotonic() < deadline:
        d.poll()
        time.sleep(0.001)
    assert [e.as_dict() for e in seen] == expected


@pytest.mark.parametrize("vector", VECTORS, ids=[v["id"] for v in VECTORS])
def test_vector_through_pty(raw_pty: tuple[int, str], vector: dict[str, Any]) -> None:
    master, path = raw_pty
    seen: list[Event] = []
    d = SpaceballDriver(path, timings=FAST, event_sink=seen.append)
    try:
        wait_for(d, lambda _: d.connected)
        for chunk in vector["chunks_hex"]:
            os.write(master, bytes.fromhex(chunk))
            hold(d, 0.02)
        assert_events(d, seen, vector["expected_events"])
    finally:
        d.close()


@pytest.mark.parametrize("vector", VECTORS, ids=[v["id"] for v in VECTORS])
def test_vector_through_pty_byte_by_byte(raw_pty: tuple[int, str], vector: dict[str, Any]) -> None:
    """Every vector one byte per read: each byte is written only once the driver has
    read the previous one (the tty's input queue, FIONREAD, is empty), so the
    driver's reads split the stream at every byte boundary."""
    master, path = raw_pty
    slave = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    seen: list[Event] = []
    d = SpaceballDriver(path, timings=FAST, event_sink=seen.append)
    pending = bytearray(4)
    try:
        wait_for(d, lambda _: d.connected)
        for b in bytes.fromhex("".join(vector["chunks_hex"])):
            os.write(master, bytes((b,)))
            deadline = time.monotonic() + 1.0
            while True:
                d.poll()
                fcntl.ioctl(slave, termios.FIONREAD, pending)
                if int.from_bytes(pending, sys.byteorder) == 0:
                    break
                assert time.monotonic() < deadline, "the driver stopped reading"
        assert_events(d, seen, vector["expected_events"])
    finally:
        d.close()
        os.close(slave)


@pytest.fixture
def emulators() -> Iterator[Callable[..., SpaceballEmulator]]:
    made: list[SpaceballEmulator] = []

    def factory(model: str = "2003", **kw: Any) -> SpaceballEmulator:
        kw.setdefault("boot_delay_s", 0.0)
        emu = SpaceballEmulator(model, **kw).start()
        made.append(emu)
        return emu

    yield factory
    for emu in made:
        emu.stop()


def read_until(port: serial.SerialBase, end: bytes, timeout_s: float = 2.0) -> bytes:
    buf = b""
    deadline = time.monotonic() + timeout_s
    while not buf.endswith(end) and time.monotonic() < deadline:
        buf += port.read(256)
        time.sleep(0.001)
    return buf


def read_crs(port: serial.SerialBase, count: int, timeout_s: float = 2.0) -> bytes:
    buf = b""
    deadline = time.monotonic() + timeout_s
    while buf.count(b"\r") < count and time.monotonic() < deadline:
        buf += port.read(256)
        time.sleep(0.001)
    return buf


def exchange(port: serial.SerialBase, command: bytes, end: bytes = b"\r") -> bytes:
    port.write(command + b"\r")
    return read_until(port, end)


def open_port(emu: SpaceballEmulator) -> serial.SerialBase:
    return serial.serial_for_url(emu.port, baudrate=9600, timeout=0)


def test_emulator_power_up_banner_bytes(emulators: Callable[..., SpaceballEmulator]) -> None:
    emu = emulators("2003", boot_delay_s=0.3)
    with open_port(emu) as port:
        assert read_until(port, b"1991.\r") == BANNER_2003
    emu = emulators("4000FLX", boot_delay_s=0.3, crlf=True, leading_nuls=3, xoff_on_reset=True)
    with open_port(emu) as port:
        got = read_until(port, b"1997.\r\n")
        # the reset-start XOFF is written at plug-in, usually before open() flushes the input
        assert got.removeprefix(b"\x13") == (
            b"\x00\x00\x00\x11\r@1 Spaceball alive and well after a poweron reset.\r\n"
            b"@2 Firmware version 2.42 created on 24-Oct-1997.\r\n"
        )


def test_emulator_2003_replies(emulators: Callable[..., SpaceballEmulator]) -> None:
    emu = emulators("2003")
    time.sleep(0.05)
    with open_port(emu) as port:
        assert exchange(port, b"hm") == b"Hm2003B\r"
        assert exchange(port, b"hv") == b"HvFirmware version 2.02 created on 11-Jun-1991\r"
        assert exchange(port, b"CB") == b"CB@\r"
        assert exchange(port, b"P@r@r") == b"P@r@r\r"
        assert exchange(port, b"P") == b"P@r@r\r"
        assert exchange(port, b"NT") == b"NT\r"
        assert exchange(port, b"FT?") == b"FT?\r"
        assert exchange(port, b"M") == b"MNNV\r"
        assert exchange(port, b"MSSV") == b"MSSV\r"
        assert exchange(port, b"Z") == b"Z" + bytes(12) + b"\r"
        assert exchange(port, b"k") == b"K@@\r"
        assert exchange(port, b"%echo") == b"%echo\r"
        assert exchange(port, b"Q") == b"?Q\r"
        port.write(b" ignored\r\tignored\r\n")
        assert exchange(port, b"k") == b"K@@\r"
        assert exchange(port, b"@RESET", b"1991.\r") == SOFT_RESET_2003
    assert emu.commands[-1] == b"@RESET" and b" ignored" not in emu.commands


def test_emulator_4000_replies(emulators: Callable[..., SpaceballEmulator]) -> None:
    emu = emulators("4000FLX", handedness="right")
    time.sleep(0.05)
    with open_port(emu) as port:
        assert exchange(port, b"hm") == b"HvFirmware version 2.42 created on 24-Oct-1997\r"
        lines = exchange(port, b'"', b"Corporation\r").split(b"\r")[:4]
        assert lines[0] == b'"1 Spaceball 4000 FLX'
        assert lines[1] == b'"2 B:12 R PnP:0 Az:0 Sns:S 2710 32' and len(lines[1]) == 34
        assert lines[3] == b'"4 Copyright(C) 1997 Spacetec IMC Corporation'
        assert exchange(port, b"YC") == b"YC\r"
        assert exchange(port, b"AE") == b"a271032E\r"
        assert exchange(port, b"A271020") == b"A271020\r"
        assert exchange(port, b"Q") == b"E\x44\x40\r"
        assert exchange(port, b"CB") == b"E\x44\x40\r"
        assert exchange(port, b"k") == b".\x60\x40\r"
        port.write(b"MSSV\r")
        got = read_crs(port, 2)  # "M", then the all-zero D that follows power-up enable
        assert got[:2] == b"M\r" and got[2:3] == b"D" and got.endswith(bytes(12) + b"\r")
        assert exchange(port, b"-") == b"-\r"
        assert exchange(port, b"@RESET", b"1997.\r") == (
            b"@1 Spaceball is alive and well after a software reset.\r"
            b"@2 Firmware version 2.42 created on 24-Oct-1997.\r"
        )


def test_emulator_motion_pacing_and_escaping(emulators: Callable[..., SpaceballEmulator]) -> None:
    emu = emulators("2003")
    time.sleep(0.05)
    parser = SpaceballParser()
    with open_port(emu) as port:
        exchange(port, b"P@r@r")
        exchange(port, b"MSSV")
        assert read_until(port, b"\r", 0.3) == b""  # enabled but at rest: silence
        emu.move((0x0D11, 0x135E, -1), (0, 0, 0))
        time.sleep(0.5)
        wire = port.read(4096)
        assert b"^M^Q^S^^" in wire  # every special byte escaped
        motions = [e for e in parser.feed(wire) if e.type == "motion"]
        assert 6 <= len(motions) <= 11  # 50 ms min = max period
        assert all(e.counts == (0x0D11, 0x135E, -1, 0, 0, 0) for e in motions)
        assert all(700 <= e.period_raw <= 1100 for e in motions[1:])  # ≈ 50 ms in 1/16 ms
        emu.release()
        time.sleep(0.4)
        rest = [e.counts for e in parser.feed(port.read(4096)) if e.type == "motion"]
        assert rest[-1] == (0,) * 6 and rest.count((0,) * 6) == 1  # one zero packet, then quiet
        exchange(port, b"P@@@@")  # period 0 → clamped to 1 ms
        emu.move((1, 0, 0), normalised=True)
        time.sleep(0.1)
        emu.release()
        time.sleep(0.1)
        counts = [e.counts for e in parser.feed(port.read(8192)) if e.type == "motion"]
        assert counts[0] == (8000, 0, 0, 0, 0, 0) and counts[-1] == (0,) * 6


def test_emulator_key_packets(emulators: Callable[..., SpaceballEmulator]) -> None:
    emu2003, emu3003, emu4000 = (
        emulators("2003"),
        emulators("3003"),
        emulators("4000FLX", compat_k=True),
    )
    time.sleep(0.05)
    with open_port(emu2003) as p1, open_port(emu3003) as p2, open_port(emu4000) as p3:
        emu2003.press({6, 7, 8, 9})
        assert read_until(p1, b"\r") == b"K^^@\r"  # 0x5E must be escaped
        emu3003.press({2})
        assert read_until(p2, b"\r") == b"KP`\r"  # right sets the pick bit as well
        emu4000.press({1, 7, 8, 12})
        assert read_until(p3, b"K\x54\x41\r") == b".\x51\xc1\rK\x54\x41\r"
        with pytest.raises(SpaceballError):
            emu3003.press({3})
    with pytest.raises(SpaceballError):
        SpaceballEmulator("5000")
    idle = SpaceballEmulator("2003")
    try:
        with pytest.raises(SpaceballError):
            idle.move((0, 0, 0))  # not started
    finally:
        idle.stop()


def test_emulator_unplug_replug_keeps_the_path(
    emulators: Callable[..., SpaceballEmulator],
) -> None:
    emu = emulators("2003")
    path, dev = emu.port, emu.device_path
    assert os.path.realpath(path) == dev
    port = open_port(emu)
    emu.unplug()
    assert not os.path.exists(path) and emu.device_path == ""
    with pytest.raises(serial.SerialException):
        time.sleep(0.01)
        port.read(10)
    port.close()
    emu.replug()
    assert emu.port == path and os.path.realpath(path) == emu.device_path


# --------------------------------------------------------------------------- driver ↔ emulator

INIT_COMMANDS = {
    "2003": [b"hm", b"CB", b"P@r@r", b"NT", b"FT?", b"FR?", b"MSSV", b"k"],
    "3003": [b"hm", b"CB", b"P@r@r", b"NT", b"FT?", b"FR?", b"MSSV", b"k"],
    "4000FLX": [b"hm", b'"', b"YS", b"M", b"k"],
}
EXPECT = {
    "2003": ("2003B", "2.02", {1, 2, 3}, {6, 9}),
    "3003": ("3003C", "2.63", {1, 2}, {8}),
    "4000FLX": ("4000FLX", "2.42", {1, 2, 3}, {7, 8, 12}),
}


@pytest.mark.parametrize("model", ["2003", "3003", "4000FLX"])
def test_driver_with_emulator(model: str, emulators: Callable[..., SpaceballEmulator]) -> None:
    emu = emulators(model)
    time.sleep(0.05)  # let the banner go out before the driver opens (open() flushes it)
    cfg = SpaceballConfig(timeout_s=0.3, rate_step=0.1, rate_max=1.0, **IDENTITY)
    d = SpaceballDriver(emu.port, cfg, timings=FAST)
    try:
        wait_for(d, lambda i: d.state == "running")
        name, firmware, throttle_buttons, other = EXPECT[model]
        assert (d.model, d.firmware) == (name, firmware)
        assert [c for c in emu.commands if c not in (b"%", b"@RESET")] == INIT_COMMANDS[model]
        # motion
        emu.move((0.5, -0.25, 0), (0, 0, 1), normalised=True)
        inp = wait_for(d, lambda i: i.axes.any())
        np.testing.assert_allclose(inp.axes, [0.5, -0.25, 0, 0, 0, 1], atol=1e-4)
        emu.release()
        inp = wait_for(d, lambda i: not i.axes.any())
        # a resting ball: no D packets, still not stale for many timeouts
        samples = hold(d, 1.0)
        assert not any(s.stale for s in samples) and not any(s.axes.any() for s in samples)
        assert emu.commands.count(b"%") >= 3
        # buttons and the throttle (3003: only buttons 1 and 2 exist → decrement only)
        emu.press(other)
        wait_for(d, lambda i: i.buttons == other)
        assert d.rate == 0.0
        emu.press(())
        wait_for(d, lambda i: not i.buttons)
        if 3 in throttle_buttons:
            for _ in range(3):
                emu.press({3})
                wait_for(d, lambda i: 3 in i.buttons)
                emu.press(())
                wait_for(d, lambda i: not i.buttons)
            assert d.rate == pytest.approx(0.3)
            emu.press({2})
            wait_for(d, lambda i: 2 in i.buttons)
            assert d.rate == pytest.approx(0.2)
            emu.press({1, 2})
            wait_for(d, lambda i: 1 in i.buttons)
            assert d.rate == 0.0
        else:
            emu.press({2})
            wait_for(d, lambda i: i.buttons == {2})
            assert d.rate == 0.0
    finally:
        d.close()


def test_driver_reset_unplug_replug(emulators: Callable[..., SpaceballEmulator]) -> None:
    emu = emulators("2003")
    cfg = SpaceballConfig(timeout_s=0.3, **IDENTITY)
    d = SpaceballDriver(emu.port, cfg, timings=FAST)
    try:
        wait_for(d, lambda i: d.state == "running")
        # the ball resets itself: re-initialised
        emu.reset("watchdog")
        wait_for(d, lambda i: d.resets == 2)
        wait_for(d, lambda i: d.state == "running" and not i.stale)
        assert emu.commands.count(b"MSSV") == 2
        # unplug: loss reported, input stale within the timeout, polls never block
        emu.move((4000, 0, 0))
        wait_for(d, lambda i: i.axes[0] > 0)
        emu.release()  # (a ball held at power-up takes that position as its zero)
        wait_for(d, lambda i: not i.axes.any())
        emu.move((4000, 0, 0))
        wait_for(d, lambda i: i.axes[0] > 0)
        t_unplug = time.monotonic()
        emu.unplug()
        inp = wait_for(d, lambda i: i.stale)
        assert time.monotonic() - t_unplug <= cfg.timeout_s + 0.2
        assert not inp.axes.any() and d.link_losses == 1
        assert any(n.kind == "lost" for n in d.notices)
        worst = 0.0
        for _ in range(100):
            t0 = time.monotonic()
            assert d.poll().stale
            worst = max(worst, time.monotonic() - t0)
            time.sleep(0.002)
        assert worst < 0.25 and not d.connected
        assert any(n.kind == "open_failed" for n in d.notices)
        # replug the same path: reconnect, re-initialise, motion flows again
        emu.release()
        emu.replug()
        assert emu.device_path and os.path.realpath(emu.port) == emu.device_path
        wait_for(d, lambda i: d.state == "running" and not i.stale, timeout_s=5.0)
        assert d.model == "2003B" and d.link_losses == 1
        emu.move((8000, 0, 0))
        wait_for(d, lambda i: i.axes[0] > 0.99)
    finally:
        d.close()


def test_driver_uses_banner_and_survives_xoff_crlf_nuls(
    emulators: Callable[..., SpaceballEmulator],
) -> None:
    emu = emulators("4000FLX", boot_delay_s=0.3, crlf=True, leading_nuls=4, xoff_on_reset=True)
    timings = DriverTimings(open_settle_s=0.0, banner_wait_s=1.0, line_wait_s=0.3)
    d = SpaceballDriver(emu.port, SpaceballConfig(timeout_s=0.3), timings=timings)
    try:
        wait_for(d, lambda i: d.state == "running" and not i.stale)
        assert b"@RESET" not in emu.commands  # the power-up banner was used
        assert d.model == "4000FLX" and d.handedness == "left"
        emu.reset("software")  # XOFF at reset start, XON with the banner
        wait_for(d, lambda i: d.resets == 2)
        wait_for(d, lambda i: d.state == "running" and not i.stale)
        emu.press({12})
        assert wait_for(d, lambda i: bool(i.buttons)).buttons == {12}
    finally:
        d.close()


def test_emulator_main_runs_until_interrupted(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    cmd = [
        sys.executable,
        "-m",
        "robocrane.devices.spaceball_emulator",
        "--model",
        "4000FLX",
        "--boot-delay",
        "0",
        "--link-dir",
        str(tmp_path),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().strip()
        assert line == str(tmp_path / "spaceball") and os.path.exists(line)
        with serial.serial_for_url(line, baudrate=9600, timeout=0) as port:
            port.write(b"h\r")
            assert b"HvFirmware version 2.42" in read_until(port, b"1997\r")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
        assert not os.path.exists(line)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)


def test_main_parses_arguments() -> None:
    with pytest.raises(SystemExit):
        main(["--model", "nope"])
