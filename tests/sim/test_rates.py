"""The plant's two rates: MuJoCo's physics step and the servo boards' step.

The rigid body and contact advance by ``physics_dt_s`` (1 ms by default), the
boards, winches and encoders by ``board_dt_s`` (1/3 ms), several per physics
step. These tests pin that the multi-rate plant stays faithful to the
single-rate one (everything at 1/3 ms), that the boards really run at their
own rate, and that a physics step too long for a model is refused.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robocrane.crane import Crane
from robocrane.errors import RobocraneError
from robocrane.poses import pose_error, pose_from_xyzrpy

from .helpers import counts_per_m, read

pytest.importorskip("mujoco")
from robocrane.sim import SimulatedCrane
from robocrane.sim import kernel as k
from robocrane.sim.options import SimOptions

SINGLE = SimOptions(physics_dt_s=1 / 3000, board_dt_s=1 / 3000)
MULTI = SimOptions()  # 1 ms physics, 1/3 ms boards


def _sideways_move(sim: SimulatedCrane, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """All six winches carry the platform 0.2 m along X by trapezoid moves; the
    platform positions and tensions every 1 ms."""
    crane = sim.crane
    cpm = counts_per_m(sim)
    side = pose_from_xyzrpy(crane.home[0, 3] + 0.2, crane.home[1, 3], crane.home[2, 3])
    target = read(sim) + np.rint((crane.cable_lengths(side) - crane.cable_lengths(crane.home))
                                 * cpm).astype(np.int64)
    sim.drives.command_position(target, 0.1 * np.abs(cpm), 0.3 * np.abs(cpm))
    n = round(seconds / 1e-3)
    per = round(1e-3 / sim.dt_s)
    pos, tens = np.empty((n, 3)), np.empty((n, 6))
    for j in range(n):
        sim.step(per)
        pos[j] = sim.pose()[:3, 3]
        tens[j] = sim.tensions()
    return pos, tens


def test_defaults_are_1_ms_physics_and_3_khz_boards(large: Crane) -> None:
    sim = SimulatedCrane(large)
    assert sim.dt_s == pytest.approx(1e-3)
    assert sim.board_steps == 3 and sim.board_dt_s == pytest.approx(1 / 3000)
    assert sim.model.opt.timestep == pytest.approx(1e-3)
    assert sim.globals[k.G_DT] == pytest.approx(1 / 3000)


def test_multi_rate_plant_follows_the_single_rate_one(large: Crane) -> None:
    """The same 0.2 m move on both plants: the platform paths agree within 0.2 mm
    and the tensions within 1 % of the largest (the multi-rate plant holds each
    cable's direction through a 1 ms physics step and reports the step's mean
    tension; measured 0.006 mm and 0.5 %)."""
    paths = [_sideways_move(SimulatedCrane(large, options=o), 3.0) for o in (SINGLE, MULTI)]
    (p1, t1), (p3, t3) = paths
    assert np.abs(p1[-1] - p1[0])[0] == pytest.approx(0.2, abs=2e-3)  # the move happened
    assert np.abs(p3 - p1).max() < 2e-4
    assert np.abs(t3 - t1).max() < 0.01 * np.abs(t1).max()


def test_boards_step_at_their_own_rate(large: Crane) -> None:
    """A velocity-profile ramp advances the board reference speed by ``a·dt_board``
    per board step: one physics step moves it by three such increments, and the
    reference position by their integral."""
    sim = SimulatedCrane(large)
    cpm = counts_per_m(sim)
    a = 0.3 * abs(cpm[0])
    sim.drives.command_velocity_profile(np.full(6, 0.05) * np.abs(cpm), np.full(6, a))
    x0 = sim.state[k.S_XR, 0]
    sim.step(1)
    db = sim.board_dt_s
    assert sim.state[k.S_VR, 0] == pytest.approx(3 * a * db, rel=1e-12)
    # x_r accumulates v after each board step: a·db²·(1 + 2 + 3)
    assert sim.state[k.S_XR, 0] - x0 == pytest.approx(6 * a * db * db, rel=1e-9)


def test_hangs_still_on_both_rates(large: Crane) -> None:
    for opts in (SINGLE, MULTI):
        sim = SimulatedCrane(large, options=opts)
        start = sim.pose()
        sim.advance_to(2.0)
        dp, dr = pose_error(start, sim.pose())
        assert dp < 1e-4 and dr < 1e-4


def test_board_step_must_divide_the_physics_step(large: Crane) -> None:
    with pytest.raises(RobocraneError, match="board_dt_s"):
        SimulatedCrane(large, options=SimOptions(physics_dt_s=1e-3, board_dt_s=0.0004))
    with pytest.raises(RobocraneError, match="board_dt_s"):
        SimulatedCrane(large, options=SimOptions(physics_dt_s=1e-3, board_dt_s=2e-3))


def test_a_physics_step_too_long_for_the_model_is_refused(large: Crane) -> None:
    """Stiff cables on a light platform: 1 ms would put the fastest mode beyond
    ω·Δt = 0.5 (stable, but no longer accurate); the plant says so and names the
    longest step that works, which then runs."""
    stiff = dataclasses.replace(large, cables=dataclasses.replace(large.cables, ea_n=2e8))
    with pytest.raises(RobocraneError, match=r"too long.*fastest mode") as err:
        SimulatedCrane(stiff)
    assert "rad/s" in str(err.value)
    sim = SimulatedCrane(stiff, options=SimOptions(physics_dt_s=1 / 3000, board_dt_s=1 / 3000))
    assert sim.fastest_mode_rad_s * sim.dt_s <= 0.5
    start = sim.pose()
    sim.advance_to(0.5)
    assert pose_error(start, sim.pose())[0] < 1e-4


def test_fastest_mode_matches_a_finite_difference_eigen_analysis(large: Crane) -> None:
    """The check's frequency is the largest of the platform modes (generalised
    eigenvalues of the statics' stiffness and the mass matrix) and the plate's."""
    sim = SimulatedCrane(large, payload_mass=300.0)
    k_mat = large.stiffness(large.home, 300.0, sim.payload_com_m)
    m = sim.total_inertial
    # the mass matrix about the origin at home (level: {P} axes are {B}'s)
    c = m.com_m
    cx = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    mass = np.block([[m.mass_kg * np.eye(3), -m.mass_kg * cx],
                     [m.mass_kg * cx, m.about(np.zeros(3))]])
    w = np.sqrt(np.abs(np.linalg.eigvals(np.linalg.solve(mass, k_mat))).max())
    plate = np.sqrt(sim.plate.stiffness_n_m / sim.plate.mass_kg)
    assert sim.fastest_mode_rad_s == pytest.approx(max(w, plate), rel=1e-6)
