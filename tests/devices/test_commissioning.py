"""Commissioning CiA 402 drives, end to end against the drive emulator over a bus.

Every test starts a :class:`DriveEmulator` and opens the drives as ``robocrane servo``
does (:func:`open_devices` on a hardware profile), on python-can's virtual bus
(in-process) or, where a second process is the point, on ``udp_multicast`` (a
group and port of the test's own, TTL 0: the frames stay on this machine):

* referencing: ``robocrane home`` at the home pose and by CiA 402 homing on a limit
  switch; servo-on refused without a valid reference, or when a drive moved;
* limits in the drives: software limits from the cable-length range; a limit switch
  and the e-stop input stop all six (and the e-stop latches while pressed);
* the drives supervise the master: killed mid-motion (SIGKILL), the emulated drives
  stop by themselves; a silenced drive stops; a lost RPDO does not leave a drive
  enabled after a stop;
* EDS-based configuration and its mismatches, reported by name;
* the 0 V load-cell start-up error; a stale emulator on the bus.

Waits are bounded polls with generous limits (a loaded 2-core machine); measured
fault-to-standstill times are printed (``-s``) and asserted against the configured
times plus a margin stated per test.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import tomllib
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("canopen")

from robocrane.devices.canopen402 import (
    HEARTBEAT_ERROR_CODE,
    CanopenDrives,
    CanopenError,
    Cia402State,
    split_udp_channel,
)
from robocrane.devices.drive_emulator import DriveEmulator, auto_group, parse_volts
from robocrane.devices.home import make_home_reference
from robocrane.devices.interfaces import DriveFault, DriveStatus
from robocrane.devices.open import HardwareDevices, open_devices
from robocrane.devices.reference import load_reference
from robocrane.errors import RobocraneError
from robocrane.hwprofile import HW_DIR, HardwareProfileError, load_hw_profile_data
from robocrane.model import load_crane

NODES = (1, 2, 3, 4, 5, 6)
CRANE = load_crane("nist-large")
CPM = np.asarray(CRANE.encoders.counts_per_m) if CRANE.encoders else np.ones(6)
HOME_LENGTHS = CRANE.cable_lengths(CRANE.home)
STOPPED_COUNTS_S = 60.0  # the emulator's velocity window: a drive slower than this is at rest
EDS = HW_DIR / "eds" / "robocrane-drive-emulator.eds"


def profile(tmp_path: Path, channel: str, interface: str = "virtual", **tables: Any) -> Any:
    """hw/nist-large-canopen.toml on a test bus: no A/D, no operator, reference in tmp_path."""
    data = tomllib.loads((HW_DIR / "nist-large-canopen.toml").read_text())
    data["drives"].update(interface=interface, channel=channel, sync_period_s=0.01)
    data["analog"] = {"backend": "none"}
    data["operator"] = {"backend": "none"}
    data["reference"] = {"file": str(tmp_path / "reference.json")}
    for name, fields in tables.items():
        data.setdefault(name, {}).update(fields)
    return load_hw_profile_data(data, str(tmp_path / "lab.toml"))


@pytest.fixture
def channel() -> str:
    return f"robocrane-commission-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def emulators() -> Iterator[Callable[..., DriveEmulator]]:
    made: list[DriveEmulator] = []

    def make(channel: str, **kw: Any) -> DriveEmulator:
        emu = DriveEmulator(NODES, interface=kw.pop("interface", "virtual"), channel=channel,
                            **kw).start()
        made.append(emu)
        return emu

    yield make
    for emu in made:
        emu.stop()


@pytest.fixture
def opened() -> Iterator[Callable[..., HardwareDevices]]:
    made: list[HardwareDevices] = []

    def make(p: Any) -> HardwareDevices:
        dev = open_devices(p, CRANE)
        made.append(dev)
        return dev

    yield make
    for dev in made:
        dev.close()


def wait(predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.002) -> float:
    """Poll ``predicate`` until it holds; the time it took [s] (fails after ``timeout_s``)."""
    t0 = time.monotonic()
    while not predicate():
        assert time.monotonic() - t0 < timeout_s, "timed out"
        time.sleep(step_s)
    return time.monotonic() - t0


def all_at_rest(emu: DriveEmulator) -> bool:
    return all(abs(d.velocity) < STOPPED_COUNTS_S for d in emu.drives.values())


def enable_and_move(d: CanopenDrives, speed_m_s: float = 0.05) -> None:
    """Enable, then run all six in profile velocity at ``speed_m_s`` of cable."""
    d.enable()
    assert d.wait_until(lambda st: bool(st.enabled.all()), 3.0), d.status().describe()
    v = np.abs(CPM) * speed_m_s
    d.command_velocity(v, np.abs(CPM) * 1.0)


# -- referencing ---------------------------------------------------------------------------
def test_servo_on_is_refused_without_a_reference(tmp_path: Path, channel: str, emulators: Any,
                                                 opened: Any) -> None:
    emulators(channel)
    dev = opened(profile(tmp_path, channel))
    assert "no reference file" in dev.reference_problem
    assert "robocrane home --hw" in dev.reference_problem and "--at-home" in dev.reference_problem
    drives = dev.drives
    drives.enable()  # what the controller's servo-on does
    st = drives.status()
    assert st.any_fault and np.all(st.fault_flags & DriveFault.NOT_REFERENCED)
    assert "robocrane home" in st.describe()[0]
    assert not st.enabled.any()


def test_home_at_the_home_pose_then_counts_read_zero_there(tmp_path: Path, channel: str,
                                                           emulators: Any, opened: Any) -> None:
    start = [1234.0, -5000.0, 77.0, 0.0, 90000.0, -3.0]  # wherever the encoders woke up
    emulators(channel, positions=start)
    p = profile(tmp_path, channel)
    with pytest.raises(HardwareProfileError, match="--at-home"):
        make_home_reference(p, CRANE)  # without the operator's confirmation
    _record, path = make_home_reference(p, CRANE, at_home=True)
    assert load_reference(path).reference_units == tuple(round(x) for x in start)
    dev = opened(p)
    assert dev.reference_problem == ""
    raw = dev.drives.read_counts(np.zeros(6, np.int64))
    np.testing.assert_array_equal(raw, 0)  # the home pose reads count 0, as the controller assumes
    dev.drives.enable()
    assert dev.drives.wait_until(lambda st: bool(st.enabled.all()), 3.0)


def test_a_drive_that_moved_unsupervised_loses_its_reference(tmp_path: Path, channel: str,
                                                             emulators: Any,
                                                             opened: Any) -> None:
    emu = emulators(channel)
    p = profile(tmp_path, channel)
    make_home_reference(p, CRANE, at_home=True)
    with emu.lock:  # drive 3 power-cycled far from home (its counter restarted elsewhere)
        emu[3].position += 0.5 * abs(CPM[2])
    dev = opened(p)
    assert "drive 3 (node 3) is 0.500 m of cable" in dev.reference_problem
    assert "robocrane home" in dev.reference_problem


def test_cia402_homing_on_the_negative_limit_switch(tmp_path: Path, channel: str,
                                                    emulators: Any, opened: Any) -> None:
    emu = emulators(channel, positions=[4000.0] * 6)
    for n in NODES:
        emu.set_limit_switches(n, negative=-3000.0)  # the mark: the switch's edge
    mark_m = HOME_LENGTHS + 0.5  # each cable is 0.5 m longer at its mark than at home
    p = profile(tmp_path, channel, reference={
        "method": "homing", "homing_method": 17, "homing_speeds_m_s": [0.2, 0.02],
        "homing_accel_m_s2": 2.0, "homing_lengths_m": [float(x) for x in mark_m],
        "homing_timeout_s": 20.0})
    record, _ = make_home_reference(p, CRANE)
    assert record.method == "homing" and record.homing_method == 17
    for d in emu.drives.values():  # the drive's position restarted at 0x607C at the mark
        assert abs(d.position) < 300, d.position  # (what it rolled on after the mark)
    dev = opened(p)
    assert dev.reference_problem == ""
    counts = dev.drives.read_counts(np.zeros(6, np.int64))
    pos = np.array([emu[n].position for n in NODES])
    np.testing.assert_allclose(counts, np.round(CPM * 0.5 + pos), atol=2)


def test_homing_with_a_method_the_drive_lacks_is_a_clear_error(tmp_path: Path, channel: str,
                                                              emulators: Any) -> None:
    emulators(channel)
    p = profile(tmp_path, channel, reference={
        "method": "homing", "homing_method": 1,
        "homing_lengths_m": [float(x) for x in HOME_LENGTHS]})
    with pytest.raises(CanopenError, match="homing error"):
        make_home_reference(p, CRANE)
    assert not (tmp_path / "reference.json").exists()


# -- limits in the drives --------------------------------------------------------------------
def test_software_limits_are_written_and_stop_all_six(tmp_path: Path, channel: str,
                                                      emulators: Any, opened: Any) -> None:
    emu = emulators(channel)
    lo, hi = float(HOME_LENGTHS.min()) - 0.01, float(HOME_LENGTHS.max()) + 0.01
    p = profile(tmp_path, channel, drives={"software_limits_m": [lo, hi]})
    make_home_reference(p, CRANE, at_home=True)
    dev = opened(p)
    for i, n in enumerate(NODES):  # 0x607D in drive units, from the cable-length range
        want = sorted(round(CPM[i] * (x - HOME_LENGTHS[i])) for x in (lo, hi))
        assert [emu[n].limit_min, emu[n].limit_max] == pytest.approx(want, abs=1)
    enable_and_move(dev.drives, 0.05)  # paying out: lengths grow towards hi
    wait(lambda: bool(dev.drives.status().fault_flags.any()), 5.0)
    st = dev.drives.status()
    assert np.any(st.fault_flags & DriveFault.POSITION_LIMIT), st.describe()
    wait(lambda: all_at_rest(emu), 3.0)
    # no drive went past its limit by more than its velocity loop's lag at 0.05 m/s while
    # it ramps down (the emulated motor lags its reference by ~2 mm here): 5 mm of cable
    slack = 0.005 * abs(CPM[0])
    for n in NODES:
        assert emu[n].limit_min - slack <= emu[n].position <= emu[n].limit_max + slack


def test_limit_switch_stops_all_six(tmp_path: Path, channel: str, emulators: Any,
                                    opened: Any) -> None:
    emu = emulators(channel)
    p = profile(tmp_path, channel)
    make_home_reference(p, CRANE, at_home=True)
    dev = opened(p)
    enable_and_move(dev.drives, 0.05)
    wait(lambda: all(abs(d.velocity) > 0.9 * 0.05 * abs(CPM[0]) for d in emu.drives.values()),
         3.0)
    n3 = emu[3]
    ahead = n3.position + (200.0 if n3.velocity > 0 else -200.0)
    if n3.velocity > 0:
        emu.set_limit_switches(3, positive=ahead)
    else:
        emu.set_limit_switches(3, negative=ahead)
    wait(lambda: bool(emu[3].digital_inputs & 0x3), 2.0, 0.0005)
    t_stop = wait(lambda: all_at_rest(emu), 3.0, 0.001)
    print(f"\nlimit switch -> all six at rest: {t_stop * 1e3:.0f} ms")
    st = dev.drives.status()
    assert st.fault_flags[2] & DriveFault.LIMIT_SWITCH, st.describe()
    # 0.05 m/s stopped at the 1 m/s² default: 50 ms of ramp, plus bus and scheduling
    assert t_stop < 1.5


def test_estop_stops_all_six_and_latches_while_pressed(tmp_path: Path, channel: str,
                                                       emulators: Any, opened: Any) -> None:
    emu = emulators(channel)
    p = profile(tmp_path, channel, estop={"source": "drive-input", "input_bit": 3})
    make_home_reference(p, CRANE, at_home=True)
    dev = opened(p)
    drives = dev.drives
    enable_and_move(drives, 0.05)
    wait(lambda: all(abs(d.velocity) > 1000 for d in emu.drives.values()), 3.0)
    emu.estop(True, bit=3, sto=False)  # the input only: the master stops all six together
    t_stop = wait(lambda: all_at_rest(emu), 3.0, 0.001)
    print(f"\ne-stop -> all six at rest: {t_stop * 1e3:.0f} ms")
    assert t_stop < 1.5
    st = drives.status()
    assert np.all(st.fault_flags & DriveFault.ESTOP), st.describe()
    drives.reset_faults()  # still pressed: it stays latched, servo-on cannot take
    drives.enable()
    time.sleep(0.2)
    st = drives.status()
    assert np.all(st.fault_flags & DriveFault.ESTOP) and not st.enabled.any()
    emu.estop(False, bit=3)
    wait(lambda: not any(din & 0x8 for din in drives.digital_inputs()), 2.0)  # released
    drives.reset_faults()
    drives.enable()
    assert drives.wait_until(lambda s: bool(s.enabled.all()) and not s.any_fault, 3.0)


def test_estop_with_safe_torque_off(tmp_path: Path, channel: str, emulators: Any,
                                    opened: Any) -> None:
    emu = emulators(channel)
    p = profile(tmp_path, channel, estop={"source": "drive-input"})
    make_home_reference(p, CRANE, at_home=True)
    dev = opened(p)
    enable_and_move(dev.drives, 0.05)
    wait(lambda: all(abs(d.velocity) > 1000 for d in emu.drives.values()), 3.0)
    emu.estop(True)  # STO: torque off and brakes on at once, in the drives
    wait(lambda: bool(np.all(dev.drives.status().fault_flags & DriveFault.ESTOP)), 2.0)
    assert all(d.state != Cia402State.OPERATION_ENABLED for d in emu.drives.values())


# -- the drives supervise the master ---------------------------------------------------------
def test_a_silenced_drive_stops_by_itself(tmp_path: Path, channel: str, emulators: Any,
                                          opened: Any) -> None:
    emu = emulators(channel)
    p = profile(tmp_path, channel)
    make_home_reference(p, CRANE, at_home=True)
    dev = opened(p)
    enable_and_move(dev.drives, 0.05)
    wait(lambda: abs(emu[4].velocity) > 1000, 3.0)
    emu.silence(4)  # off the bus: it hears no controller heartbeat either
    t = wait(lambda: emu[4].state != Cia402State.OPERATION_ENABLED and abs(emu[4].velocity)
             < STOPPED_COUNTS_S, 5.0)
    # it missed the controller's heartbeat, or SYNC (its 0x1006 watchdog), whichever first
    assert emu[4].comm_events and emu[4].comm_events[0][1] in (HEARTBEAT_ERROR_CODE, 0x8100)
    assert t < p.drives.canopen.master_timeout_s + 1.0


def test_no_drive_stays_enabled_after_a_stop_when_frames_are_lost(
        tmp_path: Path, channel: str, emulators: Any, opened: Any) -> None:
    emu = emulators(channel)
    p = profile(tmp_path, channel)
    make_home_reference(p, CRANE, at_home=True)
    dev = opened(p)
    drives = dev.drives
    drives.enable()
    assert drives.wait_until(lambda st: bool(st.enabled.all()), 3.0)
    for n in NODES:
        emu.drop_rpdos(n, 1)  # the disable command is lost on its way to every drive
    drives.disable()
    assert drives.wait_disabled(1.0)
    assert all(d.state != Cia402State.OPERATION_ENABLED for d in emu.drives.values())


MASTER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from robocrane.devices.canopen402 import CanopenDrives, Cia402Config, open_network
    channel, timeout = sys.argv[1], float(sys.argv[2])
    net = open_network("udp_multicast", channel)
    cfg = Cia402Config(counter_bits=24, sync_period_s=0.01, heartbeat_timeout_s=1.0,
                       master_heartbeat_s=0.05, master_timeout_s=timeout,
                       default_accel_counts_s2=np.full(6, 20000.0))
    d = CanopenDrives(net, (1, 2, 3, 4, 5, 6), cfg).start()
    d.enable()
    assert d.wait_until(lambda st: bool(st.enabled.all()), 5.0), d.status().describe()
    d.command_velocity(np.full(6, 2000.0), np.full(6, 20000.0))
    print("moving", flush=True)
    while True:  # the control cycle: it polls the drives until it is killed
        d.status()
        time.sleep(0.005)
""")


@pytest.mark.slow
def test_master_killed_mid_motion_the_drives_stop_by_themselves() -> None:
    channel = auto_group()
    group, port = split_udp_channel(channel)
    assert group.startswith("239.") and port is not None and 40000 <= port < 60000
    timeout_s = 0.5
    with DriveEmulator(NODES, interface="udp_multicast", channel=channel, probe=True) as emu:
        child = subprocess.Popen([sys.executable, "-c", MASTER, channel, str(timeout_s)],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert child.stdout is not None
            line = child.stdout.readline()
            assert line.strip() == "moving", child.stderr.read() if child.stderr else line
            wait(lambda: all(abs(d.velocity) > 1500 for d in emu.drives.values()), 5.0)
            os.kill(child.pid, signal.SIGKILL)  # the controller dies mid-motion
            t_stop = wait(lambda: all(d.state != Cia402State.OPERATION_ENABLED
                                      for d in emu.drives.values()) and all_at_rest(emu),
                          10.0, 0.001)
        finally:
            child.kill()
            child.wait(5.0)
        first = {HEARTBEAT_ERROR_CODE: "consumer heartbeat", 0x8100: "SYNC watchdog"}[
            min(emu.drives.values(), key=lambda d: d.comm_events[0][0]).comm_events[0][1]]
        print(f"\nmaster killed -> all six at rest and disabled: {t_stop * 1e3:.0f} ms "
              f"(first detected by the {first}; heartbeat timeout {timeout_s * 1e3:.0f} ms)")
        # the consumer time, the quick stop (2000 counts/s at 40 000 counts/s²: 50 ms) and
        # a loaded machine's scheduling
        assert t_stop < timeout_s + 1.5
        for d in emu.drives.values():
            assert d.comm_events and d.comm_events[0][1] in (HEARTBEAT_ERROR_CODE, 0x8100)


# -- EDS --------------------------------------------------------------------------------------
def test_configuration_from_the_shipped_eds(tmp_path: Path, channel: str, emulators: Any,
                                            opened: Any) -> None:
    emulators(channel, eds=str(EDS))
    p = profile(tmp_path, channel, drives={"eds": str(EDS)})
    make_home_reference(p, CRANE, at_home=True)
    dev = opened(p)
    dev.drives.enable()
    assert dev.drives.wait_until(lambda st: bool(st.enabled.all()), 3.0)


def _edited_eds(tmp_path: Path, name: str, drop: str = "",
                replace: tuple[str, str] = ("", "")) -> Path:
    text = EDS.read_text()
    if drop:  # remove one object's sections
        blocks = text.split("\n[")
        text = "\n[".join(b for b in blocks if not b.upper().startswith(drop.upper()))
    if replace[0]:
        assert replace[0] in text
        text = text.replace(replace[0], replace[1], 1)
    out = tmp_path / f"{name}.eds"
    out.write_text(text)
    return out


def test_eds_mismatches_are_reported_by_name(tmp_path: Path, channel: str, emulators: Any,
                                             opened: Any) -> None:
    emulators(channel)
    cases = [
        (_edited_eds(tmp_path, "no-limits", drop="607D"), "lacks 0x607D software position limit"),
        (_edited_eds(tmp_path, "other-type",
                     replace=("DefaultValue=0x20192", "DefaultValue=0x10020192")),
         "the drive reports device type 0x1000 = 0x00020192 but its EDS"),
        (_edited_eds(tmp_path, "not-402",
                     replace=("DefaultValue=0x20192", "DefaultValue=0x20191")),
         "is not a CiA 402 drive"),
    ]
    for path, message in cases:
        p = profile(tmp_path, channel, drives={"eds": str(path)})
        with pytest.raises(CanopenError, match=message) as info:
            opened(p)
        assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_an_eds_that_does_not_parse_is_a_one_line_error(tmp_path: Path, channel: str) -> None:
    bad = tmp_path / "bad.eds"
    bad.write_text("[1000\nParameterName=Device type\n\x00\x01garbage = = =\n")
    hw = tmp_path / "lab.toml"
    text = (HW_DIR / "nist-large-canopen.toml").read_text().replace(
        'interface = "socketcan"', 'interface = "virtual"').replace(
        'channel = "can0"', f'channel = "{channel}"\neds = "bad.eds"')
    hw.write_text(text)
    r = subprocess.run([sys.executable, "-m", "robocrane.apps.cli", "home", "--hw", str(hw),
                        "--at-home"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.eds" in lines[0] and "cannot read it" in lines[0], r.stderr


# -- bus set-up, A/D --------------------------------------------------------------------------
def test_zero_volt_load_cells_are_a_start_up_error(tmp_path: Path, channel: str,
                                                   emulators: Any, opened: Any) -> None:
    analog = {"backend": "canopen", "node_id": 10, "force_sensor_channel": 0,
              "load_cell_channels": [1, 2, 3, 4, 5, 6]}
    p = profile(tmp_path, channel, analog=analog)
    emulators(channel, analog_node=10)  # every input at 0 V: the module is not wired
    make_home_reference(p, CRANE, at_home=True)
    with pytest.raises(CanopenError, match=r"every load cell .* reads 0 V") as info:
        opened(p)
    assert "slack" in str(info.value) and "lab.toml" in str(info.value)


def test_load_cells_with_tension_start(tmp_path: Path, emulators: Any, opened: Any) -> None:
    channel = f"robocrane-ad-{uuid.uuid4().hex[:8]}"
    analog = {"backend": "canopen", "node_id": 10, "force_sensor_channel": 0,
              "load_cell_channels": [1, 2, 3, 4, 5, 6]}
    p = profile(tmp_path, channel, analog=analog)
    volts = parse_volts("1..6=1.3,0=0")
    assert volts == {0: 0.0, 1: 1.3, 2: 1.3, 3: 1.3, 4: 1.3, 5: 1.3, 6: 1.3}
    emulators(channel, analog_node=10, analog_volts=volts)
    make_home_reference(p, CRANE, at_home=True)
    dev = opened(p)
    buf = np.zeros(16)
    assert dev.analog is not None
    np.testing.assert_allclose(dev.analog.read(buf)[1:7], 1.3, atol=1e-3)


def test_a_stale_emulator_on_the_bus_is_named(tmp_path: Path, channel: str,
                                              emulators: Any) -> None:
    emulators(channel)
    with pytest.raises(RobocraneError, match=r"already answer .*stale drive emulator"):
        emulators(channel, probe=True)
    emulators(channel, probe=False)  # forced on: the master names the problem
    p = profile(tmp_path, channel)
    with pytest.raises(CanopenError, match="2 devices answer as node 1"):
        make_home_reference(p, CRANE, at_home=True)


def test_udp_channels_and_bad_values() -> None:
    assert split_udp_channel("239.1.2.3:45000") == ("239.1.2.3", 45000)
    assert split_udp_channel("239.1.2.3") == ("239.1.2.3", None)
    assert split_udp_channel("[ff15::1]:45001") == ("ff15::1", 45001)
    with pytest.raises(CanopenError, match="port must be"):
        split_udp_channel("239.1.2.3:99999")
    with pytest.raises(RobocraneError, match="--analog"):
        parse_volts("1..6")
    assert len({auto_group() for _ in range(20)}) > 15  # random: no group every run shares


def test_status_type_is_shared() -> None:
    st = DriveStatus()
    st.fault_flags[:] = int(DriveFault.ESTOP)
    st.fault_code[:] = 0xFF02
    assert st.any_fault and "emergency stop" in st.describe()[0]


def test_reference_file_errors_name_the_file_and_field(tmp_path: Path) -> None:
    from robocrane.devices.reference import (
        ReferenceError,
        make_reference,
        save_reference,
        with_positions,
    )

    path = tmp_path / "ref.json"
    path.write_text("{ not json")
    with pytest.raises(ReferenceError, match=f"{path}: not a readable reference file"):
        load_reference(path)
    p = profile(tmp_path, "unused")
    record = make_reference(p, CRANE, [0] * 6)
    save_reference(path, record)
    assert load_reference(path) == record  # the round trip
    assert not list(tmp_path.glob(".ref.json.*"))  # (no temporary file left behind)
    text = path.read_text().replace('"node_ids": [', '"node_ids": ["x", ')
    path.write_text(text)
    with pytest.raises(ReferenceError, match=f"{path}: node_ids: must be an array of 6"):
        load_reference(path)
    save_reference(path, with_positions(record, [5] * 6))
    assert load_reference(path).last_units == (5,) * 6
