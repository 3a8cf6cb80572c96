"""Servo-board emulation: trapezoidal moves, velocity modes, halt, torque path."""

from __future__ import annotations

import numpy as np
import pytest

from robocrane.crane import Crane
from robocrane.devices.interfaces import DriveFault, DriveMode, DriveStatus, WinchDrives

from .helpers import counts_per_m, read

pytest.importorskip("mujoco")
from robocrane.sim import SimulatedCrane
from robocrane.sim import kernel as k


def _trapezoid(t: np.ndarray, dist: float, v: float, a: float) -> np.ndarray:
    """Closed-form rest-to-rest trapezoid (or triangle) position at times ``t``."""
    t_acc = v / a
    if a * t_acc**2 > dist:  # triangle
        t_acc = np.sqrt(dist / a)
        v = a * t_acc
    t_cruise = (dist - a * t_acc**2) / v
    t_end = 2 * t_acc + t_cruise
    x = np.where(t < t_acc, 0.5 * a * t**2, 0.0)
    mid = (t >= t_acc) & (t < t_acc + t_cruise)
    x = np.where(mid, 0.5 * a * t_acc**2 + v * (t - t_acc), x)
    dec = (t >= t_acc + t_cruise) & (t < t_end)
    td = t_end - t
    x = np.where(dec, dist - 0.5 * a * td**2, x)
    return np.where(t >= t_end, dist, x)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_trapezoid_move_of_one_winch_follows_the_profile(crane: Crane, direction: float) -> None:
    """One winch moves 50 mm (paying out or hauling in) at v = 0.05 m/s, a = 0.2 m/s².

    * the board's reference never exceeds v_max or a_max (to rounding);
    * the measured counts follow the closed-form trapezoid within 1 mm (servo lag
      under the load change of the moving platform; measured ≈ 0.3 mm);
    * the true cable pay-out speed stays within 10 % of v_max (servo overshoot);
    * the move ends on the target within 2 counts, flagged trajectory-complete,
      and the other five winches hold within 2 counts.
    """
    sim = SimulatedCrane(crane)
    cpm = counts_per_m(sim)
    i, dist, v, a = 2, 0.05, 0.05, 0.2
    start = read(sim)
    target = start.copy()
    target[i] += round(direction * dist * cpm[i])
    vmax, amax = np.full(6, v) * np.abs(cpm), np.full(6, a) * np.abs(cpm)
    sim.drives.command_position(target, vmax, amax)
    # (the move takes 1.25 s; the integral's slow corner, ω/20, settles the last counts)
    n = round(3.0 / sim.dt_s)
    t = np.arange(1, n + 1) * sim.dt_s
    counts = np.empty((n, 6))
    vref = np.empty(n)
    speed = np.empty(n)
    for j in range(n):
        sim.step(1)
        counts[j] = read(sim)
        vref[j] = sim.state[k.S_VR, i]
        speed[j] = sim.payout_speeds()[i]
    assert np.abs(vref).max() <= vmax[i] * (1 + 1e-12)
    assert np.abs(np.diff(vref)).max() / sim.dt_s <= amax[i] * (1 + 1e-9)
    ideal = direction * _trapezoid(t, dist, v, a)
    moved = (counts[:, i] - start[i]) / cpm[i]
    assert np.abs(moved - ideal).max() < 1e-3
    assert np.abs(speed).max() < 1.1 * v
    assert abs(counts[-1, i] - target[i]) <= 2
    others = np.delete(np.arange(6), i)
    assert np.abs(counts[:, others] - start[others]).max() <= 2
    st = sim.drives.status()
    assert st.trajectory_complete.all() and st.mode[i] == DriveMode.POSITION
    assert not st.any_fault


def test_retarget_mid_move_keeps_the_limits(large: Crane) -> None:
    """A new, opposite target mid-move: the reference decelerates at a_max, reverses
    and arrives, never beyond v_max / a_max (rounding)."""
    sim = SimulatedCrane(large)
    cpm = counts_per_m(sim)
    start = read(sim)
    v, a = np.full(6, 0.1) * cpm, np.full(6, 0.3) * cpm
    fwd = start + np.array([0, int(0.1 * cpm[1]), 0, 0, 0, 0])
    sim.drives.command_position(fwd, v, a)
    vref = []
    for j in range(4500):
        if j == 600:
            sim.drives.command_position(start, v, a)
        sim.step(1)
        vref.append(sim.state[k.S_VR, 1])
    vr = np.array(vref)
    assert vr.max() <= v[1] * (1 + 1e-12) and vr.min() < -0.5 * v[1]
    assert np.abs(np.diff(vr)).max() / sim.dt_s <= a[1] * (1 + 1e-9)
    assert abs(read(sim)[1] - start[1]) <= 2


@pytest.mark.parametrize("mode", ["velocity", "velocity_profile"])
def test_velocity_modes_follow_the_ramped_speed(crane: Crane, mode: str) -> None:
    """±30 mm/s on two winches with a = 0.1 m/s²: after the ramp (0.3 s) the true
    pay-out speed is within 3 % of the command (velocity loop error, count
    quantisation); back to zero it stops (below 0.1 mm/s). The 30 ms-averaged
    true acceleration stays within 2.5 a_max: on top of the ramp the position
    loop catches up the lag it builds while breaking away from Coulomb friction
    (measured ≈ 2 a_max for velocity profiling, 1.5 for armature feedback)."""
    sim = SimulatedCrane(crane)
    cpm = counts_per_m(sim)
    cmd = np.zeros(6)
    cmd[[0, 3]] = [0.03, -0.03]
    acc = np.full(6, 0.1) * np.abs(cpm)
    getattr(sim.drives, "command_" + mode)(cmd * cpm, acc)
    speeds = []
    for j in range(6000):
        if j == 3000:
            getattr(sim.drives, "command_" + mode)(np.zeros(6), acc)
        sim.step(1)
        speeds.append(sim.payout_speeds().copy())
    sp = np.array(speeds)
    np.testing.assert_allclose(sp[1500:3000, [0, 3]], np.tile(cmd[[0, 3]], (1500, 1)),
                               atol=0.03 * 0.03)
    assert np.abs(sp[-300:]).max() < 1e-4
    window = 90  # 30 ms
    avg_acc = (sp[window:] - sp[:-window]) / (window * sim.dt_s)
    assert np.abs(avg_acc).max() < 2.5 * 0.1
    expect = DriveMode.VELOCITY if mode == "velocity" else DriveMode.VELOCITY_PROFILE
    st = sim.drives.status()
    assert (st.mode == expect).all() and st.trajectory_complete.all()


def test_halt_all_stops_the_six_together_keeping_their_ratios(large: Crane) -> None:
    """During a synchronised halt the six reference speeds keep their ratios
    (rounding) and reach zero in the same servo cycle; then the drives hold."""
    sim = SimulatedCrane(large)
    cpm = counts_per_m(sim)
    v = np.array([0.03, -0.02, 0.01, 0.0, 0.02, -0.01]) * cpm
    sim.drives.command_velocity_profile(v, np.full(6, 0.2) * cpm)
    sim.advance_to(0.5)
    sim.drives.halt_all()
    ratio0 = sim.state[k.S_VR] / sim.state[k.S_VR, 0]
    stopped = np.full(6, -1)
    for j in range(3000):
        sim.step(1)
        vr = sim.state[k.S_VR]
        if vr[0] != 0.0:
            np.testing.assert_allclose(vr / vr[0], ratio0, rtol=1e-9, atol=1e-12)
        stopped[(stopped < 0) & (vr == 0.0)] = j
    moving = v != 0.0
    assert len(set(stopped[moving])) == 1
    st = sim.drives.status()
    assert (st.mode == DriveMode.HALT).all() and st.trajectory_complete.all()
    held = read(sim)
    sim.advance_to(sim.time_s + 1.0)
    assert np.abs(read(sim) - held).max() <= 2


def test_torque_path_is_bumpless_and_saturates(large: Crane) -> None:
    """Selecting the D/A path keeps the servo's holding torque (no motion); a
    torque beyond the limit saturates at it and is flagged; NaN is refused."""
    sim = SimulatedCrane(large)
    start = sim.pose()
    sim.drives.select_torque_path()
    sim.advance_to(1.0)
    np.testing.assert_allclose(sim.pose(), start, atol=1e-9)
    assert (sim.drives.status().mode == DriveMode.TORQUE).all()
    w = large.winches
    assert w is not None
    tau = sim.motor_torques()
    tau[0] = 10.0 * w.torque_limit_nm[0]
    tau[1] = np.nan
    sim.torque_output.write_torques(tau)
    sim.step(1)
    st = sim.drives.status()
    assert sim.motor_torques()[0] == w.torque_limit_nm[0] and st.saturated[0]
    assert sim.motor_torques()[1] == 0.0 and st.fault_flags[1] & DriveFault.COMMAND
    assert st.fault_code[1] == 0x6320 and not st.any_fault  # refused, not stopping
    # a position command takes the drive back from the torque path
    sim.drives.command_position(read(sim), np.full(6, 1e3), np.full(6, 1e4))
    assert sim.drives.status().mode[0] == DriveMode.POSITION


def test_disable_applies_the_brakes_and_enable_resumes_without_a_dip(large: Crane) -> None:
    """Disabled: no torque, brakes hold the load (no motion). Enabled again, the
    drives hold where they are (pre-loaded integrators: < 0.1 mm motion)."""
    sim = SimulatedCrane(large, options=None)
    sim.drives.disable()
    st = sim.drives.status()
    assert not st.enabled.any() and st.brake_applied.all() and (st.mode == DriveMode.OFF).all()
    start, counts = sim.pose(), read(sim)
    sim.advance_to(2.0)
    assert np.all(sim.motor_torques() == 0.0)
    np.testing.assert_allclose(sim.pose(), start, atol=1e-9)
    # commands to disabled drives are refused and flagged
    sim.drives.command_position(counts, np.ones(6), np.ones(6))
    assert np.all(sim.drives.status().fault_flags & DriveFault.COMMAND)
    sim.drives.enable()
    sim.advance_to(4.0)
    assert np.abs(sim.pose()[:3, 3] - start[:3, 3]).max() < 1e-4
    assert np.abs(read(sim) - counts).max() <= 2
    st = sim.drives.status(DriveStatus())
    assert st.enabled.all() and not st.brake_applied.any()


def test_bad_commands_are_refused_not_raised(large: Crane) -> None:
    sim = SimulatedCrane(large)
    counts = read(sim)
    bad_v = np.ones(6)
    bad_v[4] = -1.0
    sim.drives.command_position(counts, bad_v, np.ones(6))
    flags = sim.drives.status().fault_flags
    assert flags[4] & DriveFault.COMMAND and not flags[0] & DriveFault.COMMAND
    with pytest.raises(Exception, match="shape"):
        sim.drives.command_velocity(np.zeros(5), np.ones(5))


def test_reused_command_arrays_are_read_afresh_and_new_ones_checked(large: Crane) -> None:
    """The drives skip re-checking an array they accepted before (the controller's
    preallocated set-points): its new contents still count, and a different,
    malformed array is still refused with a clear error."""
    sim = SimulatedCrane(large)
    cpm = np.abs(counts_per_m(sim))
    target = read(sim)
    v, a = 0.05 * cpm, 0.2 * cpm
    sim.drives.command_position(target, v, a)
    target[1] += 2000  # the same array object, new contents
    sim.drives.command_position(target, v, a)
    sim.advance_to(3.0)
    assert abs(read(sim)[1] - target[1]) <= 2
    with pytest.raises(Exception, match="shape"):
        sim.drives.command_position(target[:5], v, a)
    with pytest.raises(Exception, match="shape"):
        sim.drives.command_position(target, v, np.ones(7))
    sim.drives.command_position([int(c) for c in target], v.tolist(), a)  # lists convert


def test_status_follows_a_new_status_object_or_rebound_arrays(large: Crane) -> None:
    """The drives fill a DriveStatus through its arrays' addresses, re-taken when the
    object or one of its arrays changes; arrays of the wrong dtype are an error."""
    sim = SimulatedCrane(large)
    first = sim.drives.status(DriveStatus())
    assert first.enabled.all()
    sim.drives.disable()
    second = sim.drives.status(DriveStatus())
    assert not second.enabled.any() and first.enabled.all()  # the old one kept its snapshot
    second.brake_applied = np.zeros(6, dtype=np.bool_)
    sim.drives.status(second)
    assert second.brake_applied.all()
    second.mode = np.zeros(6)  # float64, not int8
    with pytest.raises(Exception, match="DriveStatus arrays"):
        sim.drives.status(second)


def test_sim_devices_satisfy_the_protocols(large: Crane) -> None:
    from robocrane.devices.interfaces import AnalogInputs, Clock, TorqueOutput

    sim = SimulatedCrane(large)
    assert isinstance(sim.drives, WinchDrives)
    assert isinstance(sim.torque_output, TorqueOutput)
    assert isinstance(sim.analog, AnalogInputs)
    assert isinstance(sim.clock, Clock)
    assert sim.drives.counter_bits == 24 and sim.analog.n_channels == 16
    assert [int(m) for m in DriveMode] == [k.MODE_OFF, k.MODE_POSITION, k.MODE_VELOCITY,
                                           k.MODE_VELOCITY_PROFILE, k.MODE_TORQUE, k.MODE_HALT]
    assert int(DriveFault.FOLLOWING_ERROR) == k.FAULT_FOLLOWING
    assert int(DriveFault.AMPLIFIER) == k.FAULT_AMPLIFIER


WARM_CHECK = """
import numpy as np
from robocrane.devices.interfaces import DriveStatus
from robocrane.model import load_crane
from robocrane.sim import SimulatedCrane, boards
handlers = [boards.enable, boards.disable, boards.read_counts, boards.command_position,
            boards.command_velocity, boards.select_torque_path, boards.write_torques,
            boards.halt_all, boards.status_at, boards.analog_read]
sim = SimulatedCrane(load_crane("nist-large"))
before = [len(h.signatures) for h in handlers]
d = sim.drives
counts = np.zeros(6, dtype=np.int64)
d.read_counts(counts)
d.status(DriveStatus())
d.enable()
d.command_position(counts, np.ones(6), np.ones(6))
d.command_velocity(np.zeros(6), np.ones(6))
d.command_velocity_profile(np.zeros(6), np.ones(6))
d.select_torque_path()
sim.torque_output.write_torques(np.zeros(6))
d.halt_all()
d.disable()
sim.analog.read(np.zeros(16))
after = [len(h.signatures) for h in handlers]
assert min(before) >= 1 and before == after, (before, after)
"""


def test_board_handlers_are_loaded_before_their_first_call() -> None:
    """In a fresh process, building the simulated crane loads every board handler for
    the types the devices' callers use: no call compiles or loads one (milliseconds,
    e.g. inside the control cycle that stops the crane)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    src = str(Path(__file__).resolve().parents[2] / "src")
    env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
    done = subprocess.run([sys.executable, "-c", WARM_CHECK], env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


def test_loaded_platform_near_the_upper_plane_does_not_oscillate(large: Crane) -> None:
    """Near the upper plane a loaded platform's vertical bounce is slow (~2 Hz) and lightly
    damped; the boards holding constant set-points must not feed it (an integral corner
    too close to it grew a 29 mm, 2.2 Hz limit cycle, held only by torque saturation).
    Kicked by a 3 kN pull for 0.1 s, the swing dies away."""
    from robocrane.poses import pose_from_xyzrpy

    sim = SimulatedCrane(large, payload_mass=800.0, pose=pose_from_xyzrpy(0, 0, 0.66, 0, 0, 0))
    sim.drives.enable()
    held = read(sim).astype(np.int64)
    v = np.abs(counts_per_m(sim)) * 0.3
    sim.drives.command_position(held, v, 10 * v)
    sim.apply_external_wrench([0, 0, -3000.0, 0, 0, 0])
    sim.step(100)
    sim.apply_external_wrench(None)
    z = np.empty(4000)
    for j in range(len(z)):
        sim.step(1)
        z[j] = sim.pose()[2, 3]
    first, last = np.ptp(z[:500]), np.ptp(z[-500:])
    assert first > 0.01  # the kick did swing it
    assert last < 0.1 * first, (first, last)
