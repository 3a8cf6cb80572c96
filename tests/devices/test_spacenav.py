"""The spacenavd operator input against an emulated spacenavd on a real Unix socket.

The emulator speaks the daemon's protocol (:mod:`robocrane.devices.spacenav`):
the protocol-change handshake (version 1, or an old version-0 daemon that answers
nothing), eight-int32 motion and button packets, a daemon restart (the socket
closes, the file goes, a new daemon listens), a cut connection and garbage. End
to end, a held deflection moves the simulated crane (``hw/sim-spacenav.toml``,
paced in real time); a stopped daemon stops it (stale input) and a restarted one
drives it again.
"""

from __future__ import annotations

import time
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from robocrane.devices.interfaces import OperatorInput
from robocrane.devices.spacenav import (
    PACKET,
    UEV_MOTION,
    SpacenavDriver,
    spacenav_config,
)
from robocrane.devices.spacenav_emulator import SpacenavdEmulator
from robocrane.hwprofile import InputMapping


@pytest.fixture
def sock(tmp_path: Path) -> str:
    return str(tmp_path / "spnav.sock")


@pytest.fixture
def daemon(sock: str) -> Iterator[SpacenavdEmulator]:
    emu = SpacenavdEmulator(sock).start()
    yield emu
    emu.stop()


def poll_until(driver: SpacenavDriver, predicate: Callable[[OperatorInput], bool],
               timeout_s: float = 5.0) -> OperatorInput:
    """Read every 2 ms until ``predicate`` holds (fails after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while True:
        inp = driver.read()
        if predicate(inp):
            return inp
        assert time.monotonic() < deadline, (inp, list(driver.notices))
        time.sleep(0.002)


def connected(driver: SpacenavDriver, daemon: SpacenavdEmulator) -> None:
    poll_until(driver, lambda inp: driver.connected)
    assert daemon.wait_clients(1)


def test_handshake_motion_and_buttons(daemon: SpacenavdEmulator, sock: str) -> None:
    driver = SpacenavDriver(sock, reconnect_interval_s=0.05)
    connected(driver, daemon)
    assert driver.protocol == 1
    inp = driver.read()
    assert not inp.stale and not inp.axes.any()  # connected and at rest: fresh zero
    daemon.hold([175, 0, 0, 0, 0, 0])  # half of the 350 full scale along device x
    inp = poll_until(driver, lambda i: bool(i.axes[0] > 0))
    dz = 0.05  # the default dead zone, rescaled: (0.5 - dz) / (1 - dz)
    assert inp.axes[0] == pytest.approx((0.5 - dz) / (1 - dz), abs=1e-9)
    daemon.hold([0, -175, 0, 0, 0, 0])  # device -y (cap pushed down) is crane +z (down)
    inp = poll_until(driver, lambda i: bool(i.axes[2] > 0))
    assert inp.axes[0] == 0.0 and inp.axes[1] == 0.0
    daemon.hold(None)
    poll_until(driver, lambda i: not i.axes.any())
    daemon.button(0, True)  # device button 0 is button 1 (the seed's rate zero)
    daemon.button(2, True)
    assert poll_until(driver, lambda i: len(i.buttons) == 2).buttons == {1, 3}
    daemon.button(0, False)
    assert poll_until(driver, lambda i: i.buttons == {3}).buttons == {3}
    driver.close()


def test_profile_mapping_fields_apply() -> None:
    cfg = spacenav_config(InputMapping(dead_zone=(0.0,) * 6, full_scale=(100.0,) * 6,
                                       permutation=(1, 0, 2, 3, 4, 5),
                                       signs=(-1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
                                       scales=(0.5,) * 6), 0.3)
    assert cfg.timeout_s == 0.3 and cfg.full_scale_counts == (100.0,) * 6
    m = cfg.device_to_crane()
    assert m[0, 1] == -1.0 and m[1, 0] == 1.0


def test_a_held_motion_that_stops_refreshing_is_stale(daemon: SpacenavdEmulator,
                                                       sock: str) -> None:
    driver = SpacenavDriver(sock, spacenav_config(None, 0.2), reconnect_interval_s=0.05)
    connected(driver, daemon)
    daemon.motion([300, 0, 0, 0, 0, 0])  # one report of a deflected cap, then nothing
    poll_until(driver, lambda i: bool(i.axes[0] > 0))
    inp = poll_until(driver, lambda i: i.stale, timeout_s=2.0)
    assert not inp.axes.any()
    driver.close()


def test_old_daemon_without_the_protocol_change(sock: str) -> None:
    with SpacenavdEmulator(sock, protocol=0) as daemon:
        driver = SpacenavDriver(sock, reconnect_interval_s=0.05)
        poll_until(driver, lambda inp: driver.connected)
        assert driver.protocol == 0
        assert daemon.wait_clients(1)
        daemon.hold([0, 0, 0, 0, 0, 200])
        poll_until(driver, lambda i: bool(i.axes[4] != 0))  # device rz is crane ry (signed)
        driver.close()


def test_daemon_restart_and_disconnect_then_recovery(daemon: SpacenavdEmulator,
                                                      sock: str) -> None:
    driver = SpacenavDriver(sock, reconnect_interval_s=0.05)
    connected(driver, daemon)
    daemon.hold([200, 0, 0, 0, 0, 0])
    poll_until(driver, lambda i: bool(i.axes[0] > 0))
    daemon.button(1, True)
    poll_until(driver, lambda i: i.buttons == {2})
    daemon.stop()  # the daemon exits (a restart: systemctl restart spacenavd)
    inp = poll_until(driver, lambda i: i.stale)
    assert not inp.axes.any() and not inp.buttons  # nothing held over from the old link
    assert driver.notices[-1].kind in ("lost", "connect_failed")
    daemon.start()
    connected(driver, daemon)
    assert not driver.read().stale
    daemon.hold([0, 0, 200, 0, 0, 0])
    poll_until(driver, lambda i: bool(i.axes[1] != 0))
    daemon.drop_clients()  # the connection is cut, the daemon lives: reconnect
    poll_until(driver, lambda i: i.stale)
    poll_until(driver, lambda i: not i.stale and bool(i.axes[1] != 0))
    driver.close()


def test_garbage_and_split_packets_never_raise(daemon: SpacenavdEmulator, sock: str) -> None:
    driver = SpacenavDriver(sock, reconnect_interval_s=0.05)
    connected(driver, daemon)
    packet = PACKET.pack(UEV_MOTION, 100, 0, 0, 0, 0, 0, 8)
    daemon.send_raw(packet[:13])  # a packet split over two reads
    driver.read()
    daemon.send_raw(packet[13:])
    poll_until(driver, lambda i: bool(i.axes[0] > 0))
    daemon.send_raw(b"\xde\xad\xbe\xef" * 8)  # not spacenavd's
    inp = poll_until(driver, lambda i: i.stale)
    assert not inp.axes.any()
    assert driver.notices[-1].kind == "garbage" and "\n" not in driver.notices[-1].detail
    assert sock in driver.notices[-1].detail
    connected(driver, daemon)  # and it reconnects
    driver.close()


def test_no_daemon_is_stale_with_a_notice(tmp_path: Path) -> None:
    driver = SpacenavDriver(str(tmp_path / "none.sock"))
    inp = driver.read()
    assert inp.stale and "is spacenavd running?" in driver.notices[-1].detail
    driver.close()


@pytest.mark.slow
def test_spacenavd_moves_the_simulated_crane(daemon: SpacenavdEmulator, sock: str) -> None:
    pytest.importorskip("mujoco")
    from robocrane.control.controller import Controller
    from robocrane.control.settings import settings_from_profile
    from robocrane.devices.open import open_devices
    from robocrane.hwprofile import HW_DIR, load_hw_profile_data
    from robocrane.model import load_crane

    data = tomllib.loads((HW_DIR / "sim-spacenav.toml").read_text())
    data["operator"]["socket"] = sock
    profile = load_hw_profile_data(data, str(HW_DIR / "sim-spacenav.toml"))
    crane = load_crane("nist-large")
    with open_devices(profile, crane) as devices:
        assert isinstance(devices.operator, SpacenavDriver)
        ctl = Controller(crane, devices, "daqp", settings_from_profile(profile, crane))
        ctl.start()
        clock = devices.clock

        def run(seconds: float) -> None:
            t = clock.now()
            end = t + seconds
            while t < end:
                ctl.step()
                t += ctl.dt
                clock.sleep_until(t)

        run(0.2)
        assert daemon.wait_clients(1)
        ctl.command("servo")

        def x() -> float:  # the simulated crane's true platform position
            return float(devices.plant.pose()[0, 3])

        x0 = x()
        daemon.hold([300, 0, 0, 0, 0, 0])  # device +x: crane +X
        run(1.5)
        assert not ctl.status.stale_input and not ctl.status.fault, ctl.status.fault
        x1 = x()
        assert x1 > x0 + 0.005, (x0, x1)
        daemon.stop()  # the daemon goes away mid-motion: stale, the command ramps to zero
        run(1.0)
        assert ctl.status.stale_input
        x2 = x()
        run(0.5)
        assert abs(x() - x2) < 2e-3  # it came to rest
        daemon.start()
        assert np.isfinite(x2)
        t0 = time.monotonic()
        while ctl.status.stale_input:  # recovery: the driver reconnects by itself
            run(0.1)
            assert time.monotonic() - t0 < 5.0
        daemon.wait_clients(1)
        daemon.hold([300, 0, 0, 0, 0, 0])
        run(1.0)
        assert x() > x2 + 0.003
        ctl.command("stop")
        run(0.5)
