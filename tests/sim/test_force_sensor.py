"""The leaf-spring force sensor under the platform, load cells, joystick channels."""

from __future__ import annotations

import numpy as np
import pytest

import robocrane
from robocrane.crane import Crane

from .helpers import command_lengths, damped_options

pytest.importorskip("mujoco")
from robocrane.sim import SimulatedCrane, contact_force_from_volts, joystick_leg_volts


@pytest.mark.parametrize(("model", "obstacle", "lower_m"),
                         [("nist-large", "work-table", 0.035), ("nist-mobile", "crate", 0.022),
                          ("nist-mobile", "floor", 0.015)])
def test_lowering_onto_a_box_reads_the_supported_weight(model: str, obstacle: str,
                                                        lower_m: float) -> None:
    """The platform starts with the plate 10 mm above the box and is lowered by
    ``lower_m`` through the six winches. The force from the A/D voltage equals
    the weight the box supports — gravity minus what the cables hold along the
    sensor axis, from the plant's tensions, independent of the sensor model —
    within 2 % (the issue's tolerance; measured to 1e-6 once settled), and
    MuJoCo's contact force agrees."""
    crane = robocrane.load_crane(model)
    fs = crane.force_sensor
    assert fs is not None
    box = next(o for o in crane.obstacles if o.name == obstacle)
    top = box.pose[2, 3] - box.half_extents_m[2]
    x, y = (box.pose[0, 3], box.pose[1, 3]) if obstacle != "floor" else (-0.2, -0.2)
    start = robocrane.pose_from_xyzrpy(x, y, top - fs.position_m[2] - 0.01)
    sim = SimulatedCrane(crane, pose=start, payload_mass=0.0, options=damped_options(crane))
    below = start.copy()
    below[2, 3] += lower_m
    command_lengths(sim, crane.cable_lengths(below) - crane.cable_lengths(start), 0.02, 0.1)
    sim.advance_to(8.0)
    volts = sim.analog.read(np.zeros(16))
    sensed = contact_force_from_volts(fs, float(volts[0]))
    pose, t = sim.pose(), sim.tensions()
    u = crane.cable_vectors(pose)
    u /= np.linalg.norm(u, axis=1)[:, None]
    net = (t[:, None] * u).sum(axis=0) + crane.total_mass(0.0) * crane.gravity
    supported = float(net @ pose[:3, 2])  # along platform Z (down): what the box must hold
    assert supported > 0.05 * crane.total_mass(0.0) * 9.8  # a real share of the weight
    assert sensed == pytest.approx(supported, rel=0.02)
    assert 0.0 < sim.sensor_deflection_m() < fs.max_deflection_m
    contact = sim.contact_force()
    assert float(-contact @ pose[:3, 2]) == pytest.approx(supported, rel=0.02)


def test_no_contact_reads_the_offset_and_load_cells_read_tension(large: Crane) -> None:
    """Free hanging: the plate reads offset_v (its weight is offset by the spring
    preload, rounding); the load cells read offset + scale·t (rounding)."""
    sim = SimulatedCrane(large)
    sim.advance_to(0.5)
    v = sim.analog.read(np.zeros(16))
    fs = large.force_sensor
    assert fs is not None
    assert v[0] == pytest.approx(fs.offset_v, abs=1e-9)
    cfg = sim.analog.config
    np.testing.assert_allclose(v[1:7], cfg.load_cell_offset_v
                               + cfg.load_cell_scale_v_per_n * sim.tensions(), rtol=1e-12)
    assert np.all(v[7:] == 0.0)


def test_stewart_joystick_channels() -> None:
    """External channels carry what is set on them; the joystick helper gives the
    neutral leg voltages of the joystick model."""
    joy = robocrane.load_joystick("stewart-joystick")
    legs = joystick_leg_volts(joy, joy.home)
    expect = joy.offset_v + joy.volts_per_m * (joy.cable_lengths(joy.home) - joy.leg_min_m)
    np.testing.assert_allclose(legs, expect)
    sim = SimulatedCrane(robocrane.load_crane("nist-mobile"))
    chans = list(sim.analog.config.joystick_channels)
    sim.analog.set_volts(chans, legs)
    np.testing.assert_allclose(sim.analog.read(np.zeros(16))[chans], np.clip(legs, -10, 10))
