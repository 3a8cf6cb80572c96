"""Clocks, the scripted operator, the device set opened from a hardware profile."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from robocrane.crane import Crane
from robocrane.devices.clock import MonotonicClock, PacedClock, SimulatedClock
from robocrane.devices.interfaces import Clock, OperatorInput, OperatorInputDevice
from robocrane.devices.scripted import ScriptedOperatorInput, ScriptStep
from robocrane.errors import RobocraneError
from robocrane.hwprofile import HardwareProfileError, load_hw_profile, load_hw_profile_data

pytest.importorskip("mujoco")
from robocrane.sim import SimulatedCrane, open_simulated

AX = np.array([0.5, 0.0, -0.25, 0.0, 0.1, 0.0])


def test_simulated_clock_is_driven_by_the_plant(large: Crane) -> None:
    """``sleep_until`` advances the plant to that time (whole 1/3 ms steps); the
    past is a no-op; 1000 periods of 1 ms land exactly on 1 s (integer steps)."""
    sim = SimulatedCrane(large)
    clock = sim.clock
    assert isinstance(clock, Clock) and clock.now() == 0.0
    for j in range(1, 1001):
        clock.sleep_until(j * 0.001)
    assert clock.now() == pytest.approx(1.0, abs=1e-12)
    clock.sleep_until(0.5)
    assert clock.now() == pytest.approx(1.0, abs=1e-12)


def test_free_standing_simulated_clock() -> None:
    c = SimulatedClock(start_s=2.0)
    c.sleep_until(3.5)
    c.advance(0.5)
    assert c.now() == 4.0
    with pytest.raises(RobocraneError):
        c.advance(-1.0)


def test_monotonic_clock_sleeps_until_the_time() -> None:
    c = MonotonicClock()
    t0 = c.now()
    assert t0 == pytest.approx(time.monotonic(), abs=0.05)
    c.sleep_until(t0 + 0.02)
    assert c.now() >= t0 + 0.02
    c.sleep_until(t0)  # in the past: returns at once


def test_paced_clock_runs_the_plant_in_real_time(large: Crane) -> None:
    sim = SimulatedCrane(large)
    c = PacedClock(sim)
    t0 = c.now()
    c.sleep_until(t0 + 0.03)
    assert c.now() >= t0 + 0.03
    # the plant reached the same instant on its own axis (to one physics step)
    assert sim.time_s == pytest.approx(t0 + 0.03 - c.origin_s, abs=sim.dt_s)


def test_scripted_operator_plays_its_timeline() -> None:
    """Piecewise constant steps; fresh while live, idle and stale before the
    first step, stale once a dropout is older than the timeout."""
    clock = SimulatedClock()
    op = ScriptedOperatorInput([(0.5, AX, {1}), (1.0, -AX, ()), (2.0, None, ()),
                                (3.0, np.zeros(6), {6, 7})], clock, timeout_s=0.25)
    assert isinstance(op, OperatorInputDevice)
    first = op.read()
    assert first.stale and first.t_s == -math.inf and not first.buttons
    np.testing.assert_array_equal(first.axes, np.zeros(6))
    clock.sleep_until(0.7)
    r = op.read()
    assert not r.stale and r.t_s == 0.7 and r.buttons == frozenset({1})
    np.testing.assert_array_equal(r.axes, AX)
    clock.sleep_until(1.5)
    np.testing.assert_array_equal(op.read().axes, -AX)
    clock.sleep_until(2.2)  # dropout: last values, last packet at 2.0, not yet stale
    r = op.read()
    assert r.t_s == 2.0 and not r.stale
    np.testing.assert_array_equal(r.axes, -AX)
    clock.sleep_until(2.3)
    assert op.read().stale
    clock.sleep_until(10.0)  # after the last step its state holds
    r = op.read()
    assert not r.stale and r.buttons == frozenset({6, 7})
    with pytest.raises(ValueError):
        r.axes[0] = 1.0  # read-only


@pytest.mark.parametrize("period, timeout", [(0.01, 0.25), (0.05, 0.03), (0.0, 0.25)])
def test_scripted_operator_reused_readings_are_what_a_lookup_gives(period: float,
                                                                     timeout: float) -> None:
    """Consecutive reads reuse the last reading between its changes (a step, a packet,
    turning stale): over a dense sweep, with reads on and beside every change, each
    read equals a fresh device's read at the same time."""
    steps = [(0.2, AX, {1}), (0.45, -AX, ()), (0.5, -AX, {3}), (0.61, None, ()),
             (0.9, np.zeros(6), ())]
    clock = SimulatedClock()
    op = ScriptedOperatorInput(steps, clock, timeout_s=timeout, packet_period_s=period)
    edges = [t for t, _a, _b in steps] + [0.61 + timeout]
    if period > 0:
        edges += [t + n * period for t, _a, _b in steps for n in range(1, 30)]
        edges += [t + n * period + timeout for t, _a, _b in steps for n in range(30)]
    times = sorted(set(np.arange(0.0, 1.3, 0.0007).tolist()
                       + [e + d for e in edges for d in (-1e-12, 0.0, 1e-12)]))
    hits = 0
    for t in times:
        clock = SimulatedClock(start_s=t)
        fresh = ScriptedOperatorInput(steps, clock, timeout_s=timeout, packet_period_s=period)
        op.clock = clock
        before = op._cache
        r, want = op.read(), fresh.read()
        hits += r is before
        assert (r.t_s, r.buttons, r.stale) == (want.t_s, want.buttons, want.stale), t
        np.testing.assert_array_equal(r.axes, want.axes)
    assert hits > (len(times) // 2 if period > 0 else -1)


def test_scripted_operator_packet_period_and_records() -> None:
    clock = SimulatedClock()
    op = ScriptedOperatorInput.from_records(
        [{"t_s": 0.0, "axes": list(AX), "buttons": [2]}, {"t_s": 1.0, "dropout": True}],
        clock, packet_period_s=0.02, timeout_s=0.1)
    clock.sleep_until(0.105)
    assert op.read().t_s == pytest.approx(0.1)
    clock.sleep_until(1.2)
    assert op.read().stale
    with pytest.raises(RobocraneError, match="step 0"):
        ScriptedOperatorInput([(0.0, [2.0, 0, 0, 0, 0, 0], ())], clock)
    with pytest.raises(RobocraneError, match="decrease"):
        ScriptedOperatorInput([ScriptStep(1.0, None), ScriptStep(0.5, None)], clock)
    with pytest.raises(RobocraneError, match="unknown field"):
        ScriptedOperatorInput.from_records([{"t_s": 0.0, "axis": [0] * 6}], clock)


def test_operator_input_shape_is_checked() -> None:
    with pytest.raises(RobocraneError):
        OperatorInput(0.0, np.zeros(5), frozenset(), False)
    idle = OperatorInput.idle(1.0)
    assert idle.stale and idle.axes.shape == (6,)


def test_open_simulated_from_the_default_profile(large: Crane) -> None:
    """hw/sim.toml: everything simulated, scripted operator on the plant's clock."""
    profile = load_hw_profile("sim")
    dev = open_simulated(profile, large, timeline=[(0.0, AX, {3})])
    assert dev.clock is dev.plant.clock and dev.drives is dev.plant.drives
    assert dev.operator is not None
    dev.clock.sleep_until(0.1)
    r = dev.operator.read()
    assert r.buttons == frozenset({3}) and not r.stale and r.t_s == pytest.approx(0.1)
    assert dev.plant.dt_s == pytest.approx(1e-3) and profile.physics_steps_per_period() == 1
    assert dev.plant.board_dt_s == pytest.approx(1 / 3000) and dev.plant.board_steps == 3


def test_open_simulated_needs_sim_drives(large: Crane) -> None:
    data = {
        "clock": {"backend": "monotonic"},
        "drives": {"backend": "canopen", "node_ids": [1, 2, 3, 4, 5, 6]},
        "torque": {"backend": "canopen", "rated_torque_nm": 10.0},
        "analog": {"backend": "none"},
        "operator": {"backend": "none"},
    }
    profile = load_hw_profile_data(data, "lab.toml")
    with pytest.raises(HardwareProfileError, match=r"drives\.backend"):
        open_simulated(profile, large)


def test_device_reads_check_their_output_arrays(large: Crane) -> None:
    """The reads run compiled entry points that take one exact array type: any other
    output array is refused with a clear error (never misread), and a good one works
    again after a refused one."""
    sim = SimulatedCrane(large)
    good_counts = np.zeros(6, dtype=np.int64)
    sim.drives.read_counts(good_counts)
    for bad in (np.zeros(6), np.zeros(7, dtype=np.int64), np.zeros(12, dtype=np.int64)[::2],
                [0] * 6):
        with pytest.raises(RobocraneError, match="read_counts"):
            sim.drives.read_counts(bad)  # type: ignore[arg-type]
    assert np.array_equal(sim.drives.read_counts(np.zeros(6, dtype=np.int64)), good_counts)
    good_volts = sim.analog.read(np.zeros(16))
    for bad in (np.zeros(16, dtype=np.float32), np.zeros(15), np.zeros(32)[::2]):
        with pytest.raises(RobocraneError, match="A/D"):
            sim.analog.read(bad)
    np.testing.assert_array_equal(sim.analog.read(np.zeros(16)), good_volts)
    # command arrays: a strided (non-contiguous) view is accepted through the checked path
    target = np.zeros(12, dtype=np.int64)[::2]
    target[:] = good_counts
    v = np.full(6, 1e5)
    a = np.full(6, 1e6)
    sim.drives.enable()
    sim.drives.command_position(target, v, a)
    sim.drives.command_position(target, v, a)  # (again: not kept, so checked again)
    sim.step(20)
    assert not sim.drives.status().any_fault
