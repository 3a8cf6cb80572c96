"""The simulated crane at rest: equilibrium against the statics, mass properties,
cable geometry against MuJoCo's tendons, external wrench."""

from __future__ import annotations

import numpy as np
import pytest

import robocrane
from robocrane.crane import Crane
from robocrane.errors import RobocraneError
from robocrane.poses import pose_error

from ..conftest import random_poses
from .helpers import damped_options, elastic_equilibrium

mujoco = pytest.importorskip("mujoco")
from robocrane.sim import SimOptions, SimulatedCrane  # noqa: E402
from robocrane.sim import kernel as k  # noqa: E402


def _hangs_still(sim: SimulatedCrane, seconds: float = 10.0) -> None:
    """Drift below 1 mm and 1 mrad over ``seconds`` (the issue's limits), tensions
    within 1 % of the statics at the start pose (the issue's limit)."""
    start = sim.pose()
    statics = sim.statics_tensions(start)
    sim.advance_to(seconds)
    dp, dr = pose_error(start, sim.pose())
    assert dp < 1e-3 and dr < 1e-3, (dp, dr)
    np.testing.assert_allclose(sim.tensions(), statics, rtol=0.01)


def test_hangs_still_at_home_with_the_model_payload(crane: Crane) -> None:
    sim = SimulatedCrane(crane)  # payload None: the model's default payload
    _hangs_still(sim)
    assert sim.time_s == pytest.approx(10.0)


def test_hangs_still_with_a_heavy_off_centre_payload(large: Crane) -> None:
    sim = SimulatedCrane(large, payload_mass=400.0, payload_com=(0.1, -0.05, 0.5))
    _hangs_still(sim)


def test_hangs_still_at_seeded_random_feasible_poses(crane: Crane) -> None:
    rng = np.random.default_rng(31)
    for pose in random_poses(crane, rng, 5):
        _hangs_still(SimulatedCrane(crane, pose=pose, payload_mass=0.0))


def test_hangs_still_with_sensor_noise_on(large: Crane) -> None:
    """Noise is on the readings only: the boards see the true counter, so the
    plant still hangs still (same limits)."""
    from robocrane.sim import SensorNoise

    sim = SimulatedCrane(large, seed=3, noise=SensorNoise(encoder_counts=2.0, analog_v=0.01))
    start, statics = sim.pose(), sim.statics_tensions()
    for _ in range(100):
        sim.drives.read_counts(np.zeros(6, dtype=np.int64))
        sim.analog.read(np.zeros(16))
        sim.advance_to(sim.time_s + 0.1)
    assert sim.time_s == pytest.approx(10.0)
    dp, dr = pose_error(start, sim.pose())
    assert dp < 1e-3 and dr < 1e-3
    np.testing.assert_allclose(sim.tensions(), statics, rtol=0.01)


def test_mass_properties_match_platform_plus_payload(large: Crane) -> None:
    """MuJoCo's bodies together (platform body + sensor plate) have the model's mass
    and centre of mass; checked through MuJoCo's own subtree CoM (rounding only)."""
    com = np.array([0.2, -0.1, 0.6])
    pose = robocrane.pose_from_xyzrpy(0.3, 0.1, 3.2, 0.1, -0.05, 0.3)
    sim = SimulatedCrane(large, pose=pose, payload_mass=300.0, payload_com=com)
    m, d = sim.model, sim.data
    mujoco.mj_forward(m, d)
    body = m.body("platform").id
    assert m.body_subtreemass[body] == pytest.approx(250.0 + 300.0, rel=1e-12)
    c_model = (250.0 * large.platform.com_m + 300.0 * com) / 550.0
    np.testing.assert_allclose(d.subtree_com[body], pose[:3, :3] @ c_model + pose[:3, 3],
                               atol=1e-9)


def test_kernel_cable_geometry_matches_mujoco_tendons(large: Crane) -> None:
    """The kernel's L, L̇ and generalised cable force equal MuJoCo's spatial tendons
    (ten_length, ten_velocity, −Jᵀt with the compressed ten_J) at seeded random
    moving states — rounding only."""
    sim = SimulatedCrane(large, options=SimOptions(tendons=True))
    m = sim.model
    rng = np.random.default_rng(7)
    for pose in random_poses(large, rng, 5):
        d = mujoco.MjData(m)
        d.qpos[0:3] = pose[:3, 3]
        mujoco.mju_mat2Quat(d.qpos[3:7], pose[:3, :3].ravel())
        d.qvel[0:6] = rng.normal(size=6) * 0.2
        mujoco.mj_forward(m, d)
        st, ist = sim.state.copy(), sim.istate.copy()
        st[k.S_LAM] = 0.9995 * large.cable_lengths(pose)  # every cable taut
        qfrc = np.zeros(m.nv)
        k.substep(sim.board_dt_s, d.qpos, d.qvel, qfrc, sim.params, st, ist, sim.globals)
        np.testing.assert_allclose(st[k.S_L], d.ten_length, rtol=1e-12)
        np.testing.assert_allclose(st[k.S_LDOT], d.ten_velocity, atol=1e-12)
        np.testing.assert_allclose(st[k.S_L], large.cable_lengths(pose), rtol=1e-12)
        jac = np.zeros((6, m.nv))
        for i in range(6):
            a, n = m.ten_J_rowadr[i], m.ten_J_rownnz[i]
            jac[i, m.ten_J_colind[a:a + n]] = d.ten_J[a:a + n]
        assert st[k.S_T].min() > 0.0
        np.testing.assert_allclose(qfrc, -jac.T @ st[k.S_T], atol=1e-9 * st[k.S_T].max())


def test_external_wrench_is_balanced_as_the_statics_say(large: Crane) -> None:
    """After a known wrench is applied and the platform settles, the cable tensions
    equal the statics with that wrench at the settled pose (1 %: settling residue)."""
    sim = SimulatedCrane(large, options=damped_options(large))
    wrench = np.array([150.0, -80.0, 300.0, 40.0, -60.0, 25.0])
    sim.apply_external_wrench(wrench)
    sim.advance_to(10.0)
    assert np.abs(sim.twist()).max() < 1e-5
    expected = large.tensions(sim.pose(), 0.0, (0, 0, 0), wrench)
    np.testing.assert_allclose(sim.tensions(), expected, rtol=0.01)
    # and where it settled is the elastic equilibrium of the unstretched lengths
    ref = elastic_equilibrium(large, sim.unstretched_lengths(), sim.pose(), wrench=wrench)
    dp, dr = pose_error(ref, sim.pose())
    assert dp < 1e-5 and dr < 1e-5


def test_rejects_unholdable_pose_and_plate_in_contact(large: Crane) -> None:
    with pytest.raises(RobocraneError, match="cannot hold"):
        SimulatedCrane(large, pose=robocrane.pose_from_xyzrpy(2.5, 0.0, 0.5))
    # the plate (0.15 m below the platform) inside the work table (top at z = 5.0)
    with pytest.raises(RobocraneError, match="work-table"):
        SimulatedCrane(large, pose=robocrane.pose_from_xyzrpy(0.6, -0.3, 4.9))
