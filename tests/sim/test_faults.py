"""Injected faults show up on the device interfaces as the matching status or value."""

from __future__ import annotations

import numpy as np
import pytest

from robocrane.crane import Crane
from robocrane.devices.interfaces import DriveFault, DriveMode
from robocrane.errors import RobocraneError

from .helpers import command_lengths, read

pytest.importorskip("mujoco")
from robocrane.sim import SimulatedCrane


def test_stuck_encoder_freezes_its_count_and_ends_in_a_following_error(large: Crane) -> None:
    """Stuck roller on cable 3: its count stays frozen while the cable really
    moves; the blind board winds on until its following error trips
    (DriveFault.FOLLOWING_ERROR, code 0x8611, brake applied). Cleared, it counts
    on from the frozen value (the counts in between are lost)."""
    sim = SimulatedCrane(large)
    sim.inject_fault("encoder-stuck", 2)
    frozen = read(sim)[2]
    lam0 = sim.unstretched_lengths()[2]
    command_lengths(sim, np.array([0, 0, 0.05, 0, 0, 0]), 0.05, 0.2)
    for _ in range(100):
        sim.advance_to(sim.time_s + 0.01)
        assert read(sim)[2] == frozen
    st = sim.drives.status()
    assert st.fault_flags[2] & DriveFault.FOLLOWING_ERROR and st.fault_code[2] == 0x8611
    assert st.faulted[2] and not st.enabled[2] and st.brake_applied[2]
    assert st.mode[2] == DriveMode.OFF and st.any_fault and "drive 3" in st.describe()[0]
    assert abs(sim.unstretched_lengths()[2] - lam0) > 0.015  # it really moved
    assert st.enabled[[0, 1, 3, 4, 5]].all()  # the others are untouched
    sim.clear_fault("encoder-stuck", 2)
    sim.step(10)
    assert read(sim)[2] == frozen


def test_encoder_jump_shows_at_once(large: Crane) -> None:
    sim = SimulatedCrane(large)
    before = read(sim)
    sim.inject_fault("encoder-jump", 4, counts=500)
    after = read(sim)
    assert after[4] - before[4] == 500
    np.testing.assert_array_equal(np.delete(after, 4), np.delete(before, 4))
    with pytest.raises(RobocraneError):
        sim.inject_fault("encoder-jump", 4)  # a jump needs a size


def test_drive_fault_latches_until_cleared_and_reset(large: Crane) -> None:
    """Amplifier fault on drive 2: status shows it (AMPLIFIER, 0x2310), the motor
    torque is zero and the brake holds the load (no sag: < 0.1 mm). While the
    condition lasts a reset does not clear it; after it ends, reset + enable
    brings the drive back."""
    sim = SimulatedCrane(large)
    start = sim.pose()
    sim.inject_fault("drive-fault", 1)
    sim.step(1)
    st = sim.drives.status()
    assert st.fault_flags[1] & DriveFault.AMPLIFIER and st.fault_code[1] == 0x2310
    assert not st.enabled[1] and st.brake_applied[1] and sim.motor_torques()[1] == 0.0
    sim.advance_to(2.0)
    assert np.abs(sim.pose()[:3, 3] - start[:3, 3]).max() < 1e-4
    sim.drives.reset_faults()
    sim.step(1)
    assert sim.drives.status().fault_flags[1] & DriveFault.AMPLIFIER
    sim.clear_fault("drive-fault", 1)
    sim.drives.reset_faults()
    sim.drives.enable()
    sim.step(3)
    st = sim.drives.status()
    assert st.enabled.all() and not st.any_fault and st.fault_code[1] == 0


def test_cable_losing_tension(large: Crane) -> None:
    """Cable 5 loses tension: zero tension at once, its load cell reads the
    offset, the platform sags onto the other five (it moves by more than 1 cm)."""
    sim = SimulatedCrane(large)
    start = sim.pose()
    sim.inject_fault("cable-slack", 4)
    sim.step(1)
    assert sim.tensions()[4] == 0.0
    sim.advance_to(1.0)
    v = sim.analog.read(np.zeros(16))
    assert v[5] == sim.analog.config.load_cell_offset_v
    assert np.linalg.norm(sim.pose()[:3, 3] - start[:3, 3]) > 0.01
    assert np.all(np.delete(sim.tensions(), 4) > 0.0)


def test_sensor_reads_nan(large: Crane) -> None:
    sim = SimulatedCrane(large)
    sim.inject_fault("sensor-nan", 0)
    v = sim.analog.read(np.zeros(16))
    assert np.isnan(v[0]) and np.all(np.isfinite(v[1:]))
    assert sim.analog.failed_channels == (0,)
    assert {f.kind for f in sim.faults} == {"sensor-nan"}
    sim.clear_fault("sensor-nan", 0)
    assert np.isfinite(sim.analog.read(np.zeros(16))[0]) and not sim.faults


def test_bad_fault_requests_are_refused(large: Crane) -> None:
    sim = SimulatedCrane(large)
    with pytest.raises(RobocraneError, match="unknown fault"):
        sim.inject_fault("gremlin", 0)
    with pytest.raises(RobocraneError, match="index"):
        sim.inject_fault("drive-fault", 6)
    sim.inject_fault("sensor-nan", 15)  # A/D channels go to 15
