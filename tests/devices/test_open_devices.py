"""Hardware profiles → devices → controller, end to end.

* every shipped profile in ``hw/`` loads;
* ``hw/sim-spaceball.toml``: the Spaceball emulator on a real pty drives the
  controller on the simulated crane (paced in real time), and the platform
  moves as the ball says; unplugging the ball stops it;
* ``hw/nist-large-canopen.toml`` on python-can's virtual bus: the CiA 402 drive
  emulator (plus an emulated CiA 401 A/D) and the Spaceball emulator, the
  controller in drop-in servo mode, through ``open_devices`` and through the
  ``robocrane servo`` command;
* the Stewart joystick through the simulated A/D as the operator input.

Tolerances are stated where they are used.
"""

from __future__ import annotations

import io
import json
import math
import threading
import time
import tomllib
import uuid
from collections.abc import Iterator
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robocrane.control.controller import Controller, Mode
from robocrane.control.settings import settings_from_profile
from robocrane.devices.open import HardwareDevices, open_devices
from robocrane.devices.spaceball_emulator import SpaceballEmulator
from robocrane.hwprofile import HW_DIR, HardwareProfileError, load_hw_profile, load_hw_profile_data
from robocrane.model import load_crane, load_joystick

ROOT = Path(__file__).resolve().parents[2]


def profile_with(name: str, **changes: dict[str, Any]) -> Any:
    """A shipped profile with some of its tables' fields replaced."""
    path = HW_DIR / f"{name}.toml"
    data = tomllib.loads(path.read_text())
    for table, fields in changes.items():
        data.setdefault(table, {}).update(fields)
    return load_hw_profile_data(data, str(path))


@pytest.fixture
def ball(tmp_path: Path) -> Iterator[SpaceballEmulator]:
    emu = SpaceballEmulator("4000FLX", boot_delay_s=0.05, link_dir=tmp_path).start()
    yield emu
    emu.stop()


def run_for(ctl: Controller, seconds: float) -> None:
    """Run the cycle on the devices' clock (real time for these profiles)."""
    clock = ctl.devices.clock
    t_next = clock.now()
    t_end = t_next + seconds
    while t_next < t_end:
        ctl.step()
        t_next += ctl.dt
        clock.sleep_until(t_next)


def wait_running(ctl: Controller, devices: HardwareDevices, timeout_s: float = 5.0) -> None:
    """Cycle until the Spaceball driver has initialised the ball."""
    t0 = time.monotonic()
    while getattr(devices.operator, "state", "running") != "running":
        assert time.monotonic() - t0 < timeout_s, "the Spaceball did not initialise"
        run_for(ctl, 0.05)


def test_every_shipped_profile_loads() -> None:
    names = sorted(p.stem for p in HW_DIR.glob("*.toml"))
    assert {"sim", "sim-spaceball", "nist-large-canopen"} <= set(names)
    for name in names:
        profile = load_hw_profile(name)
        assert profile.name == name and profile.source.endswith(f"{name}.toml")
    can = load_hw_profile("nist-large-canopen")
    assert can.drives.canopen is not None and len(can.drives.canopen.node_ids) == 6
    assert can.analog.backend == "canopen" and can.analog.node_id not in can.drives.canopen.node_ids
    assert can.operator.port == "/dev/ttyS0" and can.torque.backend == "canopen"


def test_profile_errors_name_the_field() -> None:
    with pytest.raises(HardwareProfileError, match=r"analog\.node_id"):
        profile_with("nist-large-canopen", analog={"node_id": 1})
    with pytest.raises(HardwareProfileError, match=r"operator\.port"):
        profile_with("sim-spaceball", operator={"port": ""})


@pytest.mark.slow
def test_spaceball_drives_the_simulated_crane(ball: SpaceballEmulator) -> None:
    crane = load_crane("nist-large")
    profile = profile_with("sim-spaceball", operator={"port": ball.port})
    with open_devices(profile, crane) as devices:
        ctl = Controller(crane, devices, "daqp", settings_from_profile(profile, crane))
        ctl.start()
        wait_running(ctl, devices)
        assert ctl.command("servo")
        run_for(ctl, 0.3)
        p0 = devices.plant.pose()[:3, 3].copy()
        # push right (device +X = crane +X) at half scale for 1.5 s
        ball.move((0.5, 0.0, 0.0), normalised=True)
        run_for(ctl, 1.5)
        ball.release()
        run_for(ctl, 1.0)  # release: the command ramps to zero and the platform stops
        p1 = devices.plant.pose()[:3, 3].copy()
        d = p1 - p0
        # the platform went +X (at rate 0.5 of a half-scale push, some cm) and not
        # elsewhere: the other axes within 10 % of the X travel
        assert d[0] > 0.02, d
        assert np.all(np.abs(d[1:]) < 0.1 * d[0]), d
        run_for(ctl, 0.5)
        np.testing.assert_allclose(devices.plant.pose()[:3, 3], p1, atol=2e-3)  # stopped
        # push down (device −Y): the platform lowers (+Z in the base frame, Z down)
        ball.move((0.0, -0.5, 0.0), normalised=True)
        run_for(ctl, 1.0)
        # unplug while pushing: the input goes stale within the timeout, the
        # command ramps to zero and the platform stops
        ball.unplug()
        t_unplug = devices.clock.now()
        stale_at = None
        while devices.clock.now() - t_unplug < profile.timeouts.operator_timeout_s + 1.0:
            run_for(ctl, 0.02)
            if stale_at is None and ctl.status.stale_input:
                stale_at = devices.clock.now() - t_unplug
        assert stale_at is not None and stale_at <= profile.timeouts.operator_timeout_s + 0.1
        p2 = devices.plant.pose()[:3, 3].copy()
        assert p2[2] - p1[2] > 0.01, (p1, p2)
        run_for(ctl, 0.5)
        np.testing.assert_allclose(devices.plant.pose()[:3, 3], p2, atol=2e-3)
        assert ctl.status.mode == Mode.RATE and not ctl.status.fault
        # replug: the driver re-initialises and the ball works again
        ball.replug()
        wait_running(ctl, devices)
        run_for(ctl, 0.3)
        assert not ctl.status.stale_input
        ctl.command("stop")
        run_for(ctl, 0.5)


# The drive emulator runs in this interpreter (python-can's virtual bus does not
# cross processes), so its heartbeat threads share the GIL with the controller,
# the Spaceball emulator and the test: a heartbeat timeout of 0.5 s instead of
# the profile's 0.1 s keeps a scheduling hiccup from reading as a lost drive.
HEARTBEAT_IN_PROCESS_S = 0.5
SYNC_IN_PROCESS_S = 0.01  # and a slower PDO exchange than the profile's 4 ms


def _can_profile(ball: SpaceballEmulator, channel: str, reference: Path) -> Any:
    return profile_with("nist-large-canopen",
                        drives={"interface": "virtual", "channel": channel,
                                "sync_period_s": SYNC_IN_PROCESS_S},
                        operator={"port": ball.port},
                        timeouts={"heartbeat_s": HEARTBEAT_IN_PROCESS_S},
                        reference={"file": str(reference)})


def _emulator(profile: Any, channel: str) -> Any:
    from robocrane.devices.drive_emulator import DriveEmulator, MotorModel

    co = profile.drives.canopen
    emu = DriveEmulator(co.node_ids, interface="virtual", channel=channel,
                        analog_node=profile.analog.node_id, motor=MotorModel()).start()
    a, crane = profile.analog, load_crane("nist-large")
    emu.analog.set_volts(a.force_sensor_channel, a.load_cell_offset_v)  # no contact
    # the load cells read the cables' static tensions at home (the controller
    # stops motion toward a tension outside limits: zero would read as slack)
    for ch, t in zip(a.load_cell_channels, crane.tensions(crane.home), strict=True):
        emu.analog.set_volts(ch, a.load_cell_offset_v + a.load_cell_scale_v_per_n * t)
    return emu


@pytest.mark.slow
def test_spaceball_drives_canopen_drives_in_servo_mode(ball: SpaceballEmulator,
                                                      tmp_path: Path) -> None:
    pytest.importorskip("canopen")
    from robocrane.devices.home import make_home_reference

    crane = load_crane("nist-large")
    channel = f"robocrane-e2e-{uuid.uuid4().hex[:8]}"
    profile = _can_profile(ball, channel, tmp_path / "reference.json")
    emu = _emulator(profile, channel)
    try:
        assert emu.analog is not None
        make_home_reference(profile, crane, at_home=True)  # the emulated crane is at home
        with open_devices(profile, crane) as devices:
            from robocrane.devices.canopen402 import CanopenAnalogInputs, CanopenDrives

            assert isinstance(devices.drives, CanopenDrives) and devices.torque is devices.drives
            assert isinstance(devices.analog, CanopenAnalogInputs)
            ctl = Controller(crane, devices, "daqp", settings_from_profile(profile, crane))
            ctl.start()
            np.testing.assert_allclose(ctl.pose_est, crane.home, atol=1e-6)  # counts 0 = home
            wait_running(ctl, devices)
            assert ctl.command("servo")
            run_for(ctl, 0.3)
            assert all(d.state.name == "OPERATION_ENABLED" for d in emu.drives.values())
            ball.move((0.5, 0.0, 0.0), normalised=True)
            run_for(ctl, 1.5)
            ball.release()
            run_for(ctl, 1.0)
            assert not ctl.status.fault, ctl.status.fault
            # the drives moved the cables as the inverse kinematics of a +X move says:
            # the pose estimated from their encoders went +X, and the emulated motors
            # sit at the counts of the commanded lengths (within 1 mm of cable)
            x = ctl.pose_est[:3, 3] - crane.home[:3, 3]
            assert x[0] > 0.01 and np.all(np.abs(x[1:]) < 0.1 * x[0]), x
            lengths = crane.cable_lengths(ctl.pose_est)
            cpm = np.asarray(crane.encoders.counts_per_m)
            motor = np.array([emu[n].position for n in profile.drives.canopen.node_ids])
            np.testing.assert_allclose(motor / cpm, lengths - crane.cable_lengths(crane.home),
                                       atol=1e-3)
            # a fault on one drive stops all six and the controller latches it
            emu.inject_fault(profile.drives.canopen.node_ids[3], 0x2310)
            ball.move((0.5, 0.0, 0.0), normalised=True)
            run_for(ctl, 0.5)
            assert ctl.status.fault and "drive 4" in ctl.status.fault
            run_for(ctl, 0.5)
            assert max(abs(emu[n].velocity) for n in profile.drives.canopen.node_ids) < 60
    finally:
        emu.stop()


@pytest.mark.slow
def test_robocrane_servo_command_runs_on_canopen(ball: SpaceballEmulator, tmp_path: Path) -> None:
    pytest.importorskip("canopen")
    from robocrane.apps.cli import main

    channel = f"robocrane-cli-{uuid.uuid4().hex[:8]}"
    text = (HW_DIR / "nist-large-canopen.toml").read_text()
    text = text.replace('interface = "socketcan"', 'interface = "virtual"')
    text = text.replace('channel = "can0"', f'channel = "{channel}"')
    text = text.replace('port = "/dev/ttyS0"', f'port = "{ball.port}"')
    text = text.replace("heartbeat_s = 0.5 ", f"heartbeat_s = {HEARTBEAT_IN_PROCESS_S} ")
    text = text.replace("sync_period_s = 0.004 ", f"sync_period_s = {SYNC_IN_PROCESS_S} ")
    hw = tmp_path / "lab.toml"
    hw.write_text(text)
    profile = load_hw_profile(hw)
    emu = _emulator(profile, channel)
    try:
        with redirect_stdout(io.StringIO()):  # the reference: the crane stands at home
            assert main(["home", "--hw", str(hw), "--at-home"]) == 0
        assert profile.reference is not None and Path(profile.reference.file).exists()
        # the operator twists the ball (about crane Z) once it is initialised: a
        # reset re-zeroes the ball, so a push held through it reads zero
        def operator() -> None:
            if ball.wait_for_command(b"k", timeout_s=10.0):
                ball.move((0.0, 0.0, 0.0), (0.0, 0.5, 0.0), normalised=True)

        twist = threading.Thread(target=operator, daemon=True)
        twist.start()
        out = io.StringIO()
        with redirect_stdout(out):
            # a ball that was plugged in long ago sends no banner: the driver waits
            # for one (2 s), resets the ball and initialises it, then the twist acts
            code = main(["servo", "--hw", str(hw), "--duration", "5", "--servo-on", "--json",
                         "--print-every", "0.5"])
        assert code == 0
        lines = [json.loads(line) for line in out.getvalue().splitlines()]
        rows = [r for r in lines if "loop" not in r]
        assert lines[-1]["loop"]["cycles"] > 100  # the loop's timing, at exit
        assert rows and all(not r["fault"] for r in rows)
        assert 0.0 <= rows[0]["t_s"] < 1.0  # status times from the start
        assert rows[0]["stale_input"] and not rows[-1]["stale_input"]
        assert rows[-1]["mode"] == "rate"
        # the twist turned the platform: every cable changed length (> 1 mm), and
        # the drives ended disabled (Ctrl-C / the end of --duration stops the crane)
        cpm = float(np.abs(load_crane("nist-large").encoders.counts_per_m).min())
        assert all(abs(d.position) > 1e-3 * cpm for d in emu.drives.values()), [
            (d.position, d.state.name) for d in emu.drives.values()]
        assert all(d.state.name != "OPERATION_ENABLED" for d in emu.drives.values())
    finally:
        emu.stop()


def test_stewart_joystick_through_the_simulated_ad() -> None:
    from robocrane.sim.analog import joystick_leg_volts

    crane = load_crane("nist-large")
    joy = load_joystick("stewart-joystick")
    profile = profile_with("sim", operator={"backend": "stewart-joystick"})
    with open_devices(profile, crane) as devices:
        ctl = Controller(crane, devices, "daqp", settings_from_profile(profile, crane))
        channels = profile.analog.joystick_channels
        plant = devices.plant

        def hold(pose: np.ndarray) -> None:
            plant.analog.set_volts(list(channels), joystick_leg_volts(joy, pose))

        hold(joy.home)
        ctl.start()
        assert ctl.command("servo")
        run_for(ctl, 0.3)
        p0 = plant.pose()[:3, 3].copy()
        displaced = np.array(joy.home)
        displaced[1, 3] += 0.5 * joy.full_scale_m  # half-scale along +Y of the joystick
        hold(displaced)
        run_for(ctl, 1.0)
        hold(joy.home)
        run_for(ctl, 0.6)
        d = plant.pose()[:3, 3] - p0
        assert d[1] > 0.01 and abs(d[0]) < 0.1 * d[1] and abs(d[2]) < 0.1 * d[1], d
        # a dead potentiometer (at a rail) makes the input stale: the platform holds
        plant.analog.set_volts([channels[2]], [0.0])
        run_for(ctl, 0.5)
        assert ctl.status.stale_input
        assert "leg 3" in devices.operator.reason  # type: ignore[attr-defined]
        assert not math.isnan(ctl.status.min_margin_n)
