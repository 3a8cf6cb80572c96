"""Force control, the stiffness mode and the friction experiment, closed loop on the sim."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import robocrane
from robocrane.apps.identification import run_friction_experiment, write_calibration
from robocrane.apps.simulate import simulate
from robocrane.config import read_toml
from robocrane.control.controller import Controller, Devices
from robocrane.control.settings import settings_from_profile
from robocrane.crane import Crane
from robocrane.devices.scripted import ScriptedOperatorInput
from robocrane.hwprofile import load_hw_profile
from robocrane.model import load_model_data
from robocrane.poses import pose_from_xyzrpy

from ..conftest import MODELS

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def large() -> Crane:
    return robocrane.load_crane(MODELS / "nist-large.toml")


def test_force_control_touch_down_settles_without_bouncing(large: Crane) -> None:
    """Touching down on the work table at the default approach speed (rate 1): the
    contact overshoots the set-point by at most 10 %, the force stays within ±2 % from
    1 s after the contact on, the plate never leaves the table again, and a set-point
    changed at run time is taken up as fast."""
    setpoint = 200.0
    tr = simulate(large, [(0.0, "button", "servo"), (0.0, "button", "rate:1"),
                          (0.2, "button", 6), (5.0, "button", "force-setpoint:300")],
                  duration_s=7.0, payload_mass=100.0, start_pose=pose_from_xyzrpy(0.6, -0.3, 4.82))
    f = tr.force_z
    contact = int(np.argmax(f > 10.0))
    assert contact > 0, "never touched"
    assert (tr.mode[300:] == "force").all()
    assert f[contact:].min() > 0.0  # no bounce: contact is kept
    k5 = int(5.0 / 0.001)
    assert f[contact:k5].max() <= 1.10 * setpoint
    settled = f[contact + 1000:k5]
    assert np.abs(settled - setpoint).max() <= 0.02 * setpoint
    after = f[k5 + 1000:]
    assert np.abs(after - 300.0).max() <= 0.02 * 300.0  # the new set-point, within 1 s
    assert f[k5:].max() <= 1.10 * 300.0
    assert tr.tensions.min() > large.cables.t_min_n


def test_force_mode_approaches_at_the_rate_and_stops_at_rate_zero(large: Crane) -> None:
    """In free space the force mode's guarded approach moves along platform Z at the
    rate times the approach speed; at rate zero it stands (button 1 stops it)."""
    tr = simulate(large, [(0.0, "button", "servo"), (0.0, "button", "rate:0.5"),
                          (0.1, "button", 6), (1.5, "button", 1)],
                  duration_s=3.0, payload_mass=100.0)
    z = tr.pose_cmd[:, 2, 3]
    v = (z[int(1.4 / 0.001)] - z[int(1.0 / 0.001)]) / 0.4
    assert v == pytest.approx(0.5 * 0.02, rel=0.02)  # rate · force_approach_speed_m_s
    assert np.ptp(z[int(2.2 / 0.001):]) < 1e-6  # stopped (within the deceleration)
    assert (tr.mode[200:] == "force").all()


def test_stiffness_mode_displacement_is_k_inverse_f(large: Crane) -> None:
    """A known external force and moment displace the platform by K⁻¹·w within 10%
    (K = diag(k_t, k_t, k_t, k_r, k_r, k_r) of the controller settings)."""
    force = np.array([300.0, -200.0, 0.0, 0.0, 0.0, 0.0])
    moment = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 120.0])
    tr = simulate(large, [(0.0, "button", "servo"), (0.1, "button", "stiffness"),
                          (1.0, "wrench", force), (5.0, "wrench", moment)],
                  duration_s=9.0, payload_mass=100.0)
    kt = kr = 2.0e4  # ControllerSettings defaults
    assert (tr.mode[200:] == "stiffness").all()
    p0 = tr.pose[900][:3, 3]
    d = tr.pose[4900][:3, 3] - p0
    np.testing.assert_allclose(d[:2], force[:2] / kt, rtol=0.10)
    assert abs(d[2]) < 0.1 * np.linalg.norm(force[:2]) / kt
    r1, r0 = tr.pose[8900][:3, :3], tr.pose[900][:3, :3]
    angle_z = np.arctan2((r1 @ r0.T)[1, 0], (r1 @ r0.T)[0, 0])
    assert angle_z == pytest.approx(moment[5] / kr, rel=0.10)


def _friction_crane() -> Crane:
    data = copy.deepcopy(read_toml(MODELS / "nist-large.toml"))
    data["winches"]["coulomb_friction_nm"] = [0.20, 0.25, 0.30, 0.35, 0.40, 0.45]
    data["winches"]["viscous_friction_nm_s"] = [0.003, 0.004, 0.005, 0.003, 0.004, 0.005]
    crane = load_model_data(data, "friction-test")
    assert isinstance(crane, Crane)
    return crane


def test_friction_experiment_recovers_known_friction(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Per-winch Coulomb and viscous friction of the simulated winches within 10%,
    written back into a copy of the hardware profile's [calibration]."""
    from robocrane.sim.options import SimOptions
    from robocrane.sim.plant import SimulatedCrane

    crane = _friction_crane()
    profile_path = tmp_path / "sim.toml"
    profile_path.write_text((MODELS.parent / "hw" / "sim.toml").read_text())
    prof = load_hw_profile(profile_path)
    sim = SimulatedCrane(crane, payload_mass=100.0, options=SimOptions.from_profile(prof))
    a = prof.analog
    dev = Devices(sim.drives, ScriptedOperatorInput([(0.0, [0.0] * 6, [])], sim.clock),
                  sim.clock, sim.torque_output, sim.analog, a.force_sensor_channel,
                  tuple(a.load_cell_channels), a.load_cell_scale_v_per_n, a.load_cell_offset_v)
    ctl = Controller(crane, dev, "daqp", settings_from_profile(prof, crane), payload_mass=100.0)
    ctl.start()
    res = run_friction_experiment(ctl)
    w = crane.winches
    assert w is not None
    np.testing.assert_allclose(res.coulomb_nm, w.coulomb_friction_nm, rtol=0.10)
    np.testing.assert_allclose(res.viscous_nm_s, w.viscous_friction_nm_s, rtol=0.10)
    assert ctl.mode.mode.name == "OFF"
    write_calibration(profile_path, res, "test run")
    again = load_hw_profile(profile_path)
    assert again.calibration is not None
    np.testing.assert_allclose(again.calibration.coulomb_nm, res.coulomb_nm, rtol=1e-5)
    np.testing.assert_allclose(again.calibration.viscous_nm_s, res.viscous_nm_s, rtol=1e-5)
    write_calibration(profile_path, res, "second run")  # replaces, does not duplicate
    assert profile_path.read_text().count("[calibration]") == 1


def test_the_force_laws_speed_changes_within_the_acceleration_limit() -> None:
    """Entered while descending, the approach's speed along platform Z comes up from the
    platform's own speed at the acceleration limit, and the admittance's steps at the
    contact are slewed the same way."""
    from robocrane.control.core.decide import ForceLaw

    dt, accel = 0.001, 0.3
    law = ForceLaw(1e-4, 0.5, 0.02, 0.05, dt, accel_m_s2=accel)
    law.reset(-0.029)  # handed over descending at 29 mm/s
    speeds = [law.speed(0.0, 200.0, 1.0, 10.0) for _ in range(300)]
    steps = np.abs(np.diff([-0.029, *speeds]))
    assert steps.max() <= accel * dt * (1 + 1e-9)
    assert speeds[0] == pytest.approx(-0.029 + accel * dt)
    assert speeds[-1] == pytest.approx(0.02)  # the approach at rate 1
    contact = [law.speed(400.0, 200.0, 1.0, 10.0) for _ in range(200)]  # a hard push back
    assert np.abs(np.diff([speeds[-1], *contact])).max() <= accel * dt * (1 + 1e-9)
    assert contact[-1] < 0.0  # backing off
