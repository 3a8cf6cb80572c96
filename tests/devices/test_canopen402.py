"""CiA 402 driver against the drive emulator, over python-can's virtual bus.

Every test starts a fresh :class:`DriveEmulator` (six canopen LocalNodes) and a
:class:`CanopenDrives` master on their own bus objects on one channel, so all
traffic (NMT, SDO configuration, PDOs, SYNC, heartbeats, EMCY) really crosses
the bus. Set ``ROBOCRANE_CAN_INTERFACE`` / ``ROBOCRANE_CAN_CHANNEL`` (e.g.
``socketcan`` / ``vcan0``) to run the same tests on a real interface; the
default is the virtual bus, which always works.

Waits are bounded polls on the drives' status; tolerances are stated per test.
"""

from __future__ import annotations

import math
import os
import time
import uuid
from collections.abc import Callable, Iterator

import numpy as np
import pytest

pytest.importorskip("canopen")
pytest.importorskip("can")

from robocrane.devices.canopen402 import (
    COMMUNICATION_CODE,
    CanopenAnalogInputs,
    CanopenDrives,
    CanopenError,
    Cia402Config,
    Cia402State,
    OpMode,
    decode_state,
    fault_of_code,
    open_network,
)
from robocrane.devices.drive_emulator import DriveEmulator, MotorModel, parse_nodes
from robocrane.devices.interfaces import (
    CounterUnwrapper,
    DriveFault,
    DriveMode,
    DriveStatus,
    OperatorInputDevice,
    TorqueOutput,
    WinchDrives,
    wrapped_difference,
)
from robocrane.errors import RobocraneError

NODES = (11, 12, 13, 14, 15, 16)
SPEED = 50_000.0  # counts/s
ACCEL = 200_000.0  # counts/s²
BITS = 24
MASK = (1 << BITS) - 1
HEARTBEAT_TIMEOUT_S = 0.1
SYNC_S = 0.01  # PDO exchange period: slow enough for six emulated drives in one interpreter


def _bus() -> tuple[str, str]:
    iface = os.environ.get("ROBOCRANE_CAN_INTERFACE", "virtual")
    channel = os.environ.get("ROBOCRANE_CAN_CHANNEL") or f"robocrane-test-{uuid.uuid4().hex[:8]}"
    return iface, channel


Rig = Callable[..., tuple[DriveEmulator, CanopenDrives]]


@pytest.fixture
def rig() -> Iterator[Rig]:
    """Factory: start an emulator and a started master; both closed afterwards."""
    made: list[tuple[DriveEmulator, CanopenDrives]] = []

    def make(positions: list[float] | None = None, motor: MotorModel | None = None,
             **cfg: object) -> tuple[DriveEmulator, CanopenDrives]:
        iface, channel = _bus()
        emu = DriveEmulator(NODES, interface=iface, channel=channel, positions=positions,
                            motor=motor or MotorModel()).start()
        options: dict[str, object] = dict(
            counter_bits=BITS, default_speed_counts_s=SPEED, default_accel_counts_s2=ACCEL,
            heartbeat_timeout_s=HEARTBEAT_TIMEOUT_S, sync_period_s=SYNC_S,
            rated_torque_nm=1.0, following_error_window_counts=5000.0)
        options.update(cfg)
        drives = CanopenDrives(open_network(iface, channel), NODES,
                               Cia402Config(**options),  # type: ignore[arg-type]
                               own_network=True)
        made.append((emu, drives))
        drives.start()
        return emu, drives

    yield make
    for emu, drives in made:
        drives.close()
        emu.stop()


def enabled(d: CanopenDrives) -> None:
    d.enable()
    assert d.wait_until(lambda st: bool(st.enabled.all()), 1.0), d.states()


def eventually(cond: Callable[[], bool], timeout_s: float = 0.5) -> bool:
    """Poll ``cond`` until it holds (the emulator acts on PDOs in its own thread)."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


def motion(emu: DriveEmulator) -> tuple[np.ndarray, np.ndarray]:
    """The emulated motors' positions [counts] and velocities [counts/s], one snapshot.

    Speed checks use these (what the drives do) rather than the master's PDO
    feedback: in one interpreter the feedback's latency jitters by tens of ms
    with the GIL, which says nothing about the drive."""
    with emu.lock:
        ds = [emu[n] for n in NODES]
        return (np.array([d.position for d in ds]), np.array([d.velocity for d in ds]))


def counts(d: CanopenDrives) -> np.ndarray:
    out = np.zeros(6, dtype=np.int64)
    return d.read_counts(out)


# -- pure functions ---------------------------------------------------------------------
def test_statusword_decoding_and_fault_codes() -> None:
    assert decode_state(0x0250) == Cia402State.SWITCH_ON_DISABLED
    assert decode_state(0x0231) == Cia402State.READY_TO_SWITCH_ON
    assert decode_state(0x0233) == Cia402State.SWITCHED_ON
    assert decode_state(0x1637) == Cia402State.OPERATION_ENABLED
    assert decode_state(0x0217) == Cia402State.QUICK_STOP_ACTIVE
    assert decode_state(0x021F) == Cia402State.FAULT_REACTION_ACTIVE
    assert decode_state(0x0208) == Cia402State.FAULT
    assert decode_state(0x0000) == Cia402State.NOT_READY_TO_SWITCH_ON
    assert fault_of_code(0x8611) == DriveFault.FOLLOWING_ERROR
    assert fault_of_code(0x7305) == DriveFault.ENCODER
    assert fault_of_code(0x8130) == DriveFault.COMMUNICATION
    assert fault_of_code(0x2310) == DriveFault.AMPLIFIER
    assert fault_of_code(0x4210) == DriveFault.AMPLIFIER
    assert fault_of_code(0x6320) == DriveFault.COMMAND
    assert fault_of_code(0) == DriveFault.NONE
    assert parse_nodes("1..6") == (1, 2, 3, 4, 5, 6)
    assert parse_nodes("11,12,13-14") == (11, 12, 13, 14)
    with pytest.raises(RobocraneError):
        parse_nodes("0..3")
    with pytest.raises(RobocraneError):
        Cia402Config(torque_sign=(1, 1, 1, 1, 1, 0.5))


# -- start-up -----------------------------------------------------------------------------
def test_startup_configures_drives_and_enables(rig: Rig) -> None:
    emu, d = rig(positions=[100.0 * k for k in range(6)])
    assert isinstance(d, WinchDrives) and isinstance(d, TorqueOutput)
    assert not isinstance(d, OperatorInputDevice)
    node = emu[NODES[2]].node
    # the mapping the master wrote by SDO is what the emulated drive now uses
    assert [v.index for v in node.rpdo[1].map] == [0x6040, 0x607A, 0x6060]
    assert [v.index for v in node.tpdo[1].map] == [0x6041, 0x6064, 0x6061]
    assert [v.index for v in node.tpdo[2].map] == [0x606C, 0x6077, 0x603F]
    assert node.tpdo[1].cob_id == 0x180 + NODES[2] and node.tpdo[1].trans_type == 1
    assert not node.tpdo[4].enabled
    assert node.sdo[0x1017].raw == round(HEARTBEAT_TIMEOUT_S * 250)  # beats 4x per timeout
    assert node.sdo[0x6065].raw == 5000 and node.sdo[0x6076].raw == 1000
    assert emu[NODES[2]].mode == OpMode.PROFILE_POSITION  # confirmed through 0x6061
    st = d.status()
    assert not st.enabled.any() and st.brake_applied.all() and (st.mode == DriveMode.OFF).all()
    np.testing.assert_array_equal(counts(d), [0, 100, 200, 300, 400, 500])
    enabled(d)
    st = d.status()
    assert (st.mode == DriveMode.POSITION).all() and not st.brake_applied.any()
    assert not st.fault_flags.any()
    time.sleep(0.1)  # enabled drives hold their position
    np.testing.assert_allclose(counts(d), [0, 100, 200, 300, 400, 500], atol=2)


def test_commands_refused_until_enabled(rig: Rig) -> None:
    _emu, d = rig()
    d.command_position(np.zeros(6, np.int64), np.full(6, SPEED), np.full(6, ACCEL))
    st = d.status()
    assert (st.fault_flags == DriveFault.COMMAND).all() and not st.any_fault
    assert (st.fault_code == 0x6320).all()
    with pytest.raises(RobocraneError):
        d.command_position(np.zeros(5, np.int64), np.full(6, SPEED), np.full(6, ACCEL))
    enabled(d)
    bad = np.full(6, SPEED)
    bad[1] = math.nan
    d.command_position(counts(d), bad, np.full(6, ACCEL))
    st = d.status()
    assert st.fault_flags[1] == DriveFault.COMMAND and not st.fault_flags[0]


def test_no_drive_on_the_bus_is_a_clear_error() -> None:
    iface, channel = _bus()
    d = CanopenDrives(open_network(iface, channel), NODES, Cia402Config(), own_network=True)
    try:
        with pytest.raises(CanopenError, match="node 11"):
            d.start()
    finally:
        d.close()


def test_op_mode_is_confirmed_by_rereading_0x6061(rig: Rig) -> None:
    _emu, d = rig()
    d.set_op_mode_sdo(0, OpMode.PROFILE_VELOCITY)
    d.set_op_mode_sdo(0, OpMode.PROFILE_POSITION)
    t0 = time.monotonic()
    with pytest.raises(CanopenError, match="0x6061 still shows 1"):
        d.set_op_mode_sdo(0, 7, timeout_s=0.05)  # interpolated position: the emulator has none
    assert time.monotonic() - t0 < 1.0


# -- modes ----------------------------------------------------------------------------------
def test_profile_position_reaches_targets_within_limits(rig: Rig) -> None:
    emu, d = rig()
    enabled(d)
    start = counts(d)
    moves = np.array([20_000, -15_000, 10_000, 0, 5_000, -20_000])
    v_max = np.array([40_000.0, 30_000, 20_000, 20_000, 10_000, 40_000])
    d.command_position((start + moves) & MASK, v_max, np.full(6, ACCEL))
    peak = np.zeros(6)
    peak_ref = np.zeros(6)
    t0 = time.monotonic()
    st = DriveStatus()
    while time.monotonic() - t0 < 3.0:
        peak = np.maximum(peak, np.abs(d.velocities_counts_s()))
        peak_ref = np.maximum(peak_ref, [abs(emu[n].v_ref) for n in NODES])
        d.status(st)
        if st.trajectory_complete.all() and time.monotonic() - t0 > 0.1:
            break
        time.sleep(0.004)
    assert st.trajectory_complete.all(), st.trajectory_complete
    # within the drives' target window (20 counts) of the target
    np.testing.assert_allclose(wrapped_difference(counts(d), start, BITS), moves, atol=20)
    # the drives' profiles keep the speed limit (0x6081) exactly; the measured speed
    # overshoots its reference by the servo loop's tracking error (3 %)
    assert np.all(peak_ref <= v_max + 1e-6), (peak_ref, v_max)
    assert np.all(peak <= v_max * 1.03 + 50), (peak, v_max)
    assert peak[0] > 0.9 * v_max[0]  # the long move reaches its cruise speed
    assert np.abs(d.status().following_error_counts).max() < 200


def test_profile_velocity_and_halt_all(rig: Rig) -> None:
    _emu, d = rig()
    enabled(d)
    v = np.array([20_000.0, -10_000, 5_000, 0, 15_000, -20_000])
    d.command_velocity(v, np.full(6, ACCEL))
    assert d.wait_until(lambda st: bool(st.trajectory_complete.all()), 1.0)
    np.testing.assert_allclose(d.velocities_counts_s(), v, atol=60)  # 50 counts/s window
    assert (d.status().mode == DriveMode.VELOCITY).all()
    d.halt_all(np.full(6, 100_000.0))
    t0 = time.monotonic()
    assert d.wait_until(lambda st: bool(st.trajectory_complete.all()), 1.0)
    t_stop = time.monotonic() - t0
    # the fastest drive stops in 20000 / 100000 = 0.2 s; the others in the same time
    assert 0.15 < t_stop < 0.5, t_stop
    st = d.status()
    assert (st.mode == DriveMode.HALT).all() and st.enabled.all()
    held = counts(d)
    time.sleep(0.1)  # then they hold (profile position, no new set-point)
    np.testing.assert_allclose(counts(d), held, atol=30)


def test_halt_keeps_the_speed_ratios(rig: Rig) -> None:
    emu, d = rig()
    enabled(d)
    v = np.array([20_000.0, 10_000, 5_000, -20_000, -10_000, 2_000])
    d.command_velocity(v, np.full(6, ACCEL))
    assert d.wait_until(lambda st: bool(st.trajectory_complete.all()), 1.0)
    d.halt_all(np.full(6, 50_000.0))  # 0.4 s stop for the fastest
    # part-way (whenever the fastest is between 30 % and 70 % of its speed; the
    # poll, not a sleep, so a loaded machine cannot skip it): every drive is at
    # the same fraction of its speed
    ratio = np.zeros(6)

    def midway() -> bool:
        ratio[:] = motion(emu)[1] / v
        return 0.3 < ratio[0] < 0.7

    assert eventually(midway, 1.0), ratio
    np.testing.assert_allclose(ratio, ratio[0], atol=0.08)


def test_velocity_profile_runs_cyclic_synchronous_position(rig: Rig) -> None:
    emu, d = rig()
    enabled(d)
    start = counts(d)
    v = np.array([10_000.0, -10_000, 5_000, 0, 20_000, -5_000])
    a = np.full(6, ACCEL)
    t0 = time.monotonic()
    mid: tuple[float, np.ndarray] | None = None
    while (t := time.monotonic()) - t0 < 0.4:
        d.command_velocity_profile(v, a)
        t_last = time.monotonic()  # the ramp down starts from the last command
        if mid is None and t - t0 > 0.2:  # cruising (the ramp takes 0.1 s at most)
            mid = (emu[NODES[0]].time_s, motion(emu)[0])
        time.sleep(SYNC_S)
    assert emu[NODES[0]].mode == OpMode.CYCLIC_SYNC_POSITION
    st = d.status()
    assert (st.mode == DriveMode.VELOCITY_PROFILE).all() and st.trajectory_complete.all()
    # at cruise the drives move at about the commanded speed: the mean over the
    # last 0.2 s of the emulator's time, to 15 % of the top speed (targets reach
    # the drives with the jitter of the test's loop and of the bus threads, so a
    # drive that fell behind catches up inside the window); the travel below is
    # the exact check
    assert mid is not None
    speed = (motion(emu)[0] - mid[1]) / (emu[NODES[0]].time_s - mid[0])
    np.testing.assert_allclose(speed, v, atol=0.15 * 20_000)
    t1 = time.monotonic()
    while time.monotonic() - t1 < 0.25:  # ramp down (0.1 s at most), then hold
        d.command_velocity_profile(np.zeros(6), a)
        time.sleep(SYNC_S)
    # ramping up (from the first command) loses v²/2a of travel and ramping down
    # (from the last) gains it back: v·(t_last − t0), to the integration's last
    # step (a·dt²/2) and the drive's position window
    target = v * (t_last - t0)
    assert eventually(lambda: bool(np.all(np.abs(
        wrapped_difference(counts(d), start, BITS) - target) < 0.01 * np.abs(v) + 30)), 1.0), (
        wrapped_difference(counts(d), start, BITS), target)
    assert np.abs(d.velocities_counts_s()).max() < 60


def test_cyclic_synchronous_position_follows_targets(rig: Rig) -> None:
    emu, d = rig()
    enabled(d)
    start = counts(d)
    t0 = time.monotonic()
    while (t := time.monotonic() - t0) < 0.3:
        d.command_cyclic_position((start + np.round(10_000 * t * np.arange(1, 7))).astype(
            np.int64) & MASK)
        time.sleep(SYNC_S)
    final = (start + np.round(10_000 * 0.3 * np.arange(1, 7))).astype(np.int64)
    d.command_cyclic_position(final & MASK)
    assert emu[NODES[5]].mode == OpMode.CYCLIC_SYNC_POSITION
    assert d.wait_until(lambda st: bool(st.trajectory_complete.all()), 1.0)
    np.testing.assert_allclose(counts(d), final & MASK, atol=2)


def test_cyclic_synchronous_torque(rig: Rig) -> None:
    emu, d = rig(torque_sign=(1, -1, 1, -1, 1, 1))
    enabled(d)
    d.select_torque_path()
    assert eventually(lambda: emu[NODES[1]].mode == OpMode.CYCLIC_SYNC_TORQUE)
    assert (d.status().mode == DriveMode.TORQUE).all()
    tau = np.array([0.1, 0.1, -0.1, 0.1, 0.0, 5.0])  # N·m; 5 N·m saturates at 3 (0x6072)
    d.write_torques(tau)
    time.sleep(0.15)
    vel = d.velocities_counts_s()
    assert vel[0] > 1000 and vel[1] < -1000 and vel[2] < -1000 and vel[3] < -1000
    assert abs(vel[4]) < 50  # no torque, friction holds it
    np.testing.assert_allclose(d.torques_nm()[:4], tau[:4], atol=0.002)  # per mille steps
    assert emu[NODES[5]].target_torque == 3000 or emu[NODES[5]].torque <= 3.0
    bad = tau.copy()
    bad[0] = math.inf
    d.write_torques(bad)
    assert d.status().fault_flags[0] == DriveFault.COMMAND
    assert eventually(lambda: emu[NODES[0]].target_torque == 0)
    d.command_velocity(np.zeros(6), np.full(6, ACCEL))  # any command takes the drives back
    assert (d.status().mode == DriveMode.VELOCITY).all()


# -- faults ----------------------------------------------------------------------------------
def test_fault_on_one_drive_halts_all_and_reports_the_emcy_code(rig: Rig) -> None:
    emu, d = rig()
    enabled(d)
    d.command_velocity(np.full(6, 20_000.0), np.full(6, ACCEL))
    assert d.wait_until(lambda st: bool(st.trajectory_complete.all()), 1.0)
    emu.inject_fault(NODES[2], 0x2310)
    assert d.wait_until(lambda st: bool(st.faulted[2]), 0.5)
    st = d.status()
    assert st.fault_flags[2] & DriveFault.AMPLIFIER and st.fault_code[2] == 0x2310
    assert "drive 3: AMPLIFIER" in st.describe()[0] and "0x2310" in st.describe()[0]
    assert not st.enabled[2] and st.brake_applied[2]
    # the driver halted the other five by itself, without a call from the controller
    others = [0, 1, 3, 4, 5]
    assert (st.mode[others] == DriveMode.HALT).all()
    assert d.wait_until(lambda s: bool(s.trajectory_complete[others].all()), 1.0)
    assert np.abs(d.velocities_counts_s()).max() < 60
    # fault reset: the drive leaves the fault state; all stay disabled until enable
    d.reset_faults()
    assert d.wait_until(lambda s: not s.fault_flags.any(), 0.5)
    assert d.wait_until(lambda s: d.states()[2] != Cia402State.FAULT, 0.5)
    assert emu[NODES[2]].error_code == 0
    st = d.status()
    assert not st.enabled.any()
    enabled(d)


def test_following_error_is_a_drive_fault(rig: Rig) -> None:
    emu, d = rig(following_error_window_counts=500.0, following_error_timeout_s=0.02)
    enabled(d)
    emu.set_load_torque(NODES[4], 10.0)  # beyond the 3 N·m the drive can give
    assert d.wait_until(lambda st: bool(st.faulted[4]), 1.0)
    st = d.status()
    assert st.fault_flags[4] & DriveFault.FOLLOWING_ERROR and st.fault_code[4] == 0x8611


def test_lost_heartbeat_is_a_communication_fault_within_the_timeout(rig: Rig) -> None:
    emu, d = rig()
    enabled(d)
    d.command_velocity(np.full(6, 10_000.0), np.full(6, ACCEL))
    assert d.wait_until(lambda st: bool(st.trajectory_complete.all()), 1.0)
    t0 = time.monotonic()
    emu.drop_heartbeat(NODES[3])
    assert d.wait_until(lambda st: bool(st.faulted[3]), 1.0)
    detected = time.monotonic() - t0
    # last beat up to one period (timeout/4) before the drop, the monitor's period on top
    assert detected < HEARTBEAT_TIMEOUT_S + 0.1, detected
    st = d.status()
    assert st.fault_flags[3] == DriveFault.COMMUNICATION
    assert st.fault_code[3] == COMMUNICATION_CODE and not st.enabled[3]
    assert (st.mode[[0, 1, 2, 4, 5]] == DriveMode.HALT).all()
    # a reset does not clear a link that is still lost
    d.reset_faults()
    assert d.wait_until(lambda s: bool(s.faulted[3]), 0.5)
    emu.restore_heartbeat(NODES[3])
    time.sleep(0.05)
    d.reset_faults()
    time.sleep(2 * HEARTBEAT_TIMEOUT_S)
    assert not d.status().any_fault
    enabled(d)


def test_silent_drive_is_lost(rig: Rig) -> None:
    emu, d = rig()
    enabled(d)
    emu.silence(NODES[0])
    assert d.wait_until(lambda st: bool(st.faulted[0]), 1.0)
    assert d.status().fault_flags[0] & DriveFault.COMMUNICATION


# -- counters and units ----------------------------------------------------------------------
def test_counter_wrap(rig: Rig) -> None:
    start = float(2**31 - 3000)  # the drive's INTEGER32 and the 24-bit counter both wrap
    _emu, d = rig(positions=[start] * 6)
    enabled(d)
    raw0 = counts(d)
    np.testing.assert_array_equal(raw0, int(start) & MASK)
    unwrap = CounterUnwrapper(BITS, raw0)
    cont = np.zeros(6, np.int64)
    d.command_position((raw0 + 6000) & MASK, np.full(6, SPEED), np.full(6, ACCEL))
    seen_small = False
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        raw = counts(d)
        unwrap.update(raw, cont)
        seen_small |= bool((raw < 1000).any())
        if d.status().trajectory_complete.all() and time.monotonic() - t0 > 0.1:
            break
        time.sleep(0.002)
    assert seen_small  # the raw counter did wrap through zero
    np.testing.assert_allclose(cont, raw0 + 6000, atol=20)
    np.testing.assert_allclose(counts(d), (raw0 + 6000) & MASK, atol=20)


def test_units_per_count_scale_positions(rig: Rig) -> None:
    emu, d = rig(positions=[2000.0] * 6, units_per_count=4.0)
    np.testing.assert_array_equal(counts(d), 500)
    enabled(d)
    d.command_position(np.full(6, 1500, np.int64), np.full(6, 10_000.0), np.full(6, 50_000.0))
    assert d.wait_until(lambda st: bool(st.trajectory_complete.all()), 2.0)
    np.testing.assert_allclose(counts(d), 1500, atol=6)
    assert abs(emu[NODES[0]].position - 6000) <= 20
    assert emu[NODES[0]].profile_velocity == 40_000  # 10 000 counts/s x 4 units/count


# -- the CiA 401 analog input module ---------------------------------------------------------
def test_cia401_analog_inputs_read_volts_and_go_nan_when_silent() -> None:
    iface, channel = _bus()
    with DriveEmulator(NODES, interface=iface, channel=channel, analog_node=20) as emu:
        assert emu.analog is not None
        emu.analog.set_volts(0, 1.25)
        emu.analog.set_volts(7, -9.5)
        emu.analog.set_volts(15, 42.0)  # beyond the converter's range: clips
        network = open_network(iface, channel)
        try:
            module = CanopenAnalogInputs(network, 20, timeout_s=0.1, sync_period_s=SYNC_S)
            module.start()
            out = np.zeros(16)
            module.read(out)
            lsb = 10.0 / 32767.0
            assert abs(out[0] - 1.25) <= lsb and abs(out[7] + 9.5) <= lsb
            assert abs(out[15] - 10.0) <= lsb and np.all(out[[1, 2, 3, 8, 14]] == 0.0)
            emu.analog.set_volts(0, -3.0)
            assert eventually(lambda: abs(module.read(out)[0] + 3.0) <= lsb)
            emu.analog.silent = True  # the module falls off the bus: every channel NaN
            assert eventually(lambda: bool(np.isnan(module.read(out)).all()), 1.0)
            module.close()
        finally:
            network.disconnect()


def test_cia401_module_that_is_absent_is_a_clear_error() -> None:
    iface, channel = _bus()
    network = open_network(iface, channel)
    try:
        with pytest.raises(CanopenError, match="node 21"):
            CanopenAnalogInputs(network, 21).start()
    finally:
        network.disconnect()
