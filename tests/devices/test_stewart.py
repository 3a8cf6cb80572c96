"""The Stewart-mechanism joystick through the A/D: calibration, forward kinematics,
normalised input, filtering and plausibility.

Voltages come from the model's own inverse kinematics
(:func:`robocrane.sim.analog.joystick_leg_volts` for the nominal calibration,
:meth:`LegCalibration.volts` for a "true" one the test makes up), fed through a
plain :class:`AnalogInputs` implementation, so the expected operator input is
known in closed form: ``axis = (|d|/full_scale − dz)/(1 − dz)`` with its sign.
"""

from __future__ import annotations

import numpy as np
import pytest

import robocrane
from robocrane.devices.clock import SimulatedClock
from robocrane.devices.interfaces import N_ANALOG_CHANNELS, AnalogInputs, OperatorInputDevice
from robocrane.devices.stewart import (
    LegCalibration,
    StewartInputConfig,
    StewartJoystickInput,
    calibrate,
    calibrate_neutral_and_displacement,
)
from robocrane.errors import ConfigError, RobocraneError
from robocrane.poses import log_so3
from robocrane.sim.analog import joystick_leg_volts

CHANNELS = (8, 9, 10, 11, 12, 13)
DT = 0.001


class FakeADC:
    """16 channels whose voltages the test sets (plus seeded noise when asked)."""

    def __init__(self, rng: np.random.Generator | None = None, noise_v: float = 0.0) -> None:
        self.volts = np.zeros(N_ANALOG_CHANNELS)
        self.rng = rng
        self.noise_v = noise_v

    @property
    def n_channels(self) -> int:
        return N_ANALOG_CHANNELS

    def set_legs(self, volts: np.ndarray) -> None:
        self.volts[list(CHANNELS)] = volts

    def read(self, out: np.ndarray) -> np.ndarray:
        out[:] = self.volts
        if self.rng is not None and self.noise_v > 0:
            out += self.rng.normal(0.0, self.noise_v, out.shape)
        return out


@pytest.fixture(scope="module")
def joy() -> robocrane.StewartJoystick:
    return robocrane.load_joystick("stewart-joystick")


def held(joy: robocrane.StewartJoystick, x: float = 0, y: float = 0, z: float = 0,
         rx: float = 0, ry: float = 0, rz: float = 0) -> np.ndarray:
    """The handle pose displaced from neutral by (x, y, z) and rotated by R(rx, ry, rz)
    in the joystick's base frame (the convention of the device's displacement)."""
    d = robocrane.pose_from_xyzrpy(x, y, z, rx, ry, rz)
    t = np.array(joy.home)
    t[:3, :3] = d[:3, :3] @ joy.home[:3, :3]
    t[:3, 3] = joy.home[:3, 3] + d[:3, 3]
    return t


def device(joy: robocrane.StewartJoystick, adc: AnalogInputs, clock: SimulatedClock,
           **cfg: object) -> StewartJoystickInput:
    return StewartJoystickInput(joy, adc, CHANNELS, clock=clock.now,
                                config=StewartInputConfig(**cfg))  # type: ignore[arg-type]


def expected(d: float, full_scale: float, dz: float) -> float:
    u = d / full_scale
    return float(np.sign(u) * max(abs(u) - dz, 0.0) / (1.0 - dz))


@pytest.mark.parametrize(("axis", "value"), [
    (0, 0.010), (0, -0.006), (1, 0.012), (2, 0.015), (2, -0.008),
    (3, 0.10), (4, -0.12), (5, 0.20),
])
def test_known_displacements_give_the_right_input(joy: robocrane.StewartJoystick, axis: int,
                                                   value: float) -> None:
    adc, clock = FakeADC(), SimulatedClock()
    dev = device(joy, adc, clock, dead_zone=0.05, filter_hz=np.inf)
    assert isinstance(dev, OperatorInputDevice)
    disp = np.zeros(6)
    disp[axis] = value
    adc.set_legs(joystick_leg_volts(joy, held(joy, *disp)))
    inp = dev.read()
    assert not inp.stale and dev.reason == "" and inp.buttons == frozenset()
    np.testing.assert_allclose(dev.displacement, disp, atol=1e-9)  # FK exact to 1e-9 m
    want = np.zeros(6)
    fs = joy.full_scale_m if axis < 3 else joy.full_scale_rad
    want[axis] = expected(value, fs, 0.05)
    np.testing.assert_allclose(inp.axes, want, atol=1e-7)
    assert inp.t_s == clock.now()


def test_dead_zone_saturation_and_axis_map(joy: robocrane.StewartJoystick) -> None:
    adc, clock = FakeADC(), SimulatedClock()
    dev = device(joy, adc, clock, dead_zone=0.1, filter_hz=np.inf)
    adc.set_legs(joystick_leg_volts(joy, held(joy, x=0.001)))  # 5 % of full scale: in the zone
    np.testing.assert_array_equal(dev.read().axes, 0.0)
    adc.set_legs(joystick_leg_volts(joy, held(joy, y=-0.03)))  # beyond full scale: saturates
    assert dev.read().axes[1] == -1.0
    swapped = device(joy, adc, clock, dead_zone=0.0, filter_hz=np.inf,
                     permutation=(1, 0, 2, 3, 4, 5), signs=(-1, 1, 1, 1, 1, 1))
    adc.set_legs(joystick_leg_volts(joy, held(joy, y=0.01)))
    np.testing.assert_allclose(swapped.read().axes, [-0.5, 0, 0, 0, 0, 0], atol=1e-7)
    with pytest.raises(ConfigError):
        StewartInputConfig(dead_zone=1.0)


def test_combined_motion_with_warm_start(joy: robocrane.StewartJoystick) -> None:
    adc, clock = FakeADC(), SimulatedClock()
    dev = device(joy, adc, clock, dead_zone=0.0, filter_hz=np.inf)
    for k in range(50):  # a slow sweep: the warm start follows it
        s = k / 49
        disp = np.array([0.01, -0.005, 0.008, 0.05, -0.04, 0.1]) * s
        adc.set_legs(joystick_leg_volts(joy, held(joy, *disp)))
        inp = dev.read()
        clock.advance(DT)
        assert not inp.stale, dev.reason
    scale = np.array([joy.full_scale_m] * 3 + [joy.full_scale_rad] * 3)
    # the rotation part is the rotation vector (log map) of R(rx, ry, rz), which is not
    # (rx, ry, rz) for a combined rotation
    rot = log_so3(robocrane.pose_from_xyzrpy(*disp)[:3, :3])
    np.testing.assert_allclose(dev.displacement, np.concatenate([disp[:3], rot]), atol=1e-9)
    np.testing.assert_allclose(inp.axes, np.concatenate([disp[:3], rot]) / scale, atol=1e-7)


def test_calibration_from_neutral_and_a_known_displacement(joy: robocrane.StewartJoystick) -> None:
    rng = np.random.default_rng(7)
    true = LegCalibration(rng.uniform(0.1, 0.4, 6), rng.uniform(80.0, 100.0, 6), joy.leg_min_m)
    adc, clock = FakeADC(), SimulatedClock()
    neutral_v = true.volts(joy.cable_lengths(joy.home))
    pushed_v = true.volts(joy.cable_lengths(held(joy, z=0.015)))
    cal = calibrate_neutral_and_displacement(joy, neutral_v, pushed_v, (0, 0, 0.015, 0, 0, 0))
    np.testing.assert_allclose(cal.offset_v, true.offset_v, atol=1e-9)
    np.testing.assert_allclose(cal.volts_per_m, true.volts_per_m, rtol=1e-9)
    probe = held(joy, x=0.008, rz=0.05)
    adc.set_legs(true.volts(joy.cable_lengths(probe)))
    dev = StewartJoystickInput(joy, adc, CHANNELS, calibration=cal, clock=clock.now,
                               config=StewartInputConfig(dead_zone=0.0, filter_hz=np.inf))
    np.testing.assert_allclose(dev.read().axes, [0.4, 0, 0, 0, 0, 0.2], atol=1e-6)
    # the nominal calibration reads the same voltages wrong
    nominal = StewartJoystickInput(joy, adc, CHANNELS, clock=clock.now,
                                   config=StewartInputConfig(dead_zone=0.0, filter_hz=np.inf))
    assert np.abs(nominal.read().axes - [0.4, 0, 0, 0, 0, 0.2]).max() > 0.05
    # averaged noisy samples, several poses: least squares
    poses = [joy.home, held(joy, z=0.01), held(joy, z=-0.01), held(joy, x=0.01, z=0.005)]
    samples = [true.volts(joy.cable_lengths(p)) + rng.normal(0, 0.002, (200, 6)) for p in poses]
    fit = calibrate(joy, samples, poses)
    np.testing.assert_allclose(fit.volts_per_m, true.volts_per_m, rtol=0.01)
    with pytest.raises(RobocraneError, match="leg"):  # a pure X push barely moves some legs
        calibrate(joy, [neutral_v, neutral_v], [joy.home, joy.home])


def test_dead_potentiometer_and_failed_channel_are_detected(
        joy: robocrane.StewartJoystick) -> None:
    adc, clock = FakeADC(), SimulatedClock()
    dev = device(joy, adc, clock, filter_hz=np.inf)
    good = joystick_leg_volts(joy, held(joy, x=0.01))
    adc.set_legs(good)
    assert not dev.read().stale
    t_good = clock.now()
    clock.advance(DT)
    stuck = good.copy()
    stuck[2] = 0.0  # wiper lost: the leg reads the low rail
    adc.set_legs(stuck)
    inp = dev.read()
    assert inp.stale and (inp.axes == 0).all() and inp.t_s == t_good
    assert "leg 3" in dev.reason and "rail" in dev.reason
    stuck[2] = joy.volts_per_m * (joy.leg_max_m - joy.leg_min_m)  # the high rail
    adc.set_legs(stuck)
    assert dev.read().stale and "leg 3" in dev.reason
    nan = good.copy()
    nan[5] = np.nan
    adc.set_legs(nan)
    assert dev.read().stale and "leg 6" in dev.reason and "NaN" in dev.reason
    adc.set_legs(good)  # recovers at once
    inp = dev.read()
    assert not inp.stale and dev.reason == "" and inp.axes[0] > 0.4
    assert dev.rejected == 3


def test_readings_no_pose_can_have_are_rejected(joy: robocrane.StewartJoystick) -> None:
    adc, clock = FakeADC(), SimulatedClock()
    dev = device(joy, adc, clock, filter_hz=np.inf)
    cal = LegCalibration.nominal(joy)
    impossible = cal.volts([0.195, 0.095, 0.195, 0.095, 0.195, 0.095])  # each in the stroke
    adc.set_legs(impossible)
    assert dev.read().stale and "fit no pose" in dev.reason
    beyond = cal.volts(joy.cable_lengths(joy.home))
    beyond[0] = cal.volts([joy.leg_max_m + 0.01] * 6)[0]
    adc.set_legs(beyond)
    dev_wide_rails = device(joy, adc, clock, filter_hz=np.inf, rail_high_v=12.0)
    assert dev_wide_rails.read().stale and "outside the stroke" in dev_wide_rails.reason


def test_noise_is_filtered(joy: robocrane.StewartJoystick) -> None:
    volts = joystick_leg_volts(joy, held(joy, x=0.01, rz=0.1))

    def run(filter_hz: float) -> np.ndarray:
        adc, clock = FakeADC(np.random.default_rng(11), noise_v=0.02), SimulatedClock()
        dev = device(joy, adc, clock, dead_zone=0.0, filter_hz=filter_hz)
        adc.set_legs(volts)
        out = []
        for _ in range(1500):
            inp = dev.read()
            assert not inp.stale, dev.reason
            out.append(inp.axes.copy())
            clock.advance(DT)
        return np.array(out[500:])  # after the filter settled (5 Hz: 32 ms time constant)

    raw = run(np.inf)
    filt = run(5.0)
    # a first-order low-pass at 5 Hz sampled at 1 kHz passes sqrt(α/(2−α)) ≈ 0.13 of
    # white noise; allow 0.3
    assert np.all(filt.std(axis=0)[[0, 5]] < 0.3 * raw.std(axis=0)[[0, 5]])
    np.testing.assert_allclose(filt.mean(axis=0), [0.5, 0, 0, 0, 0, 0.4], atol=0.02)


def test_set_neutral_and_bad_channels(joy: robocrane.StewartJoystick) -> None:
    adc, clock = FakeADC(), SimulatedClock()
    dev = device(joy, adc, clock, dead_zone=0.0, filter_hz=np.inf)
    adc.set_legs(joystick_leg_volts(joy, held(joy, z=0.004)))  # a sagging spring
    dev.read()
    dev.set_neutral()
    np.testing.assert_allclose(dev.read().axes, 0.0, atol=1e-7)
    with pytest.raises(RobocraneError):
        StewartJoystickInput(joy, adc, (1, 2, 3, 4, 5, 5))
    with pytest.raises(RobocraneError):
        StewartJoystickInput(joy, adc, (1, 2, 3, 4, 5, 16))
