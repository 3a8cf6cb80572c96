"""Statics (tensions, feasibility, stiffness) against residuals, finite differences and MuJoCo."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import robocrane
from robocrane.crane import Crane
from robocrane.errors import RobocraneError, SingularConfigurationError
from robocrane.poses import integrate_twist
from robocrane.statics import Load, external_wrench

from .conftest import random_poses

mujoco = pytest.importorskip("mujoco")


def test_tensions_balance_the_wrench(crane: Crane) -> None:
    """``W t + w = 0`` to rounding (W is well conditioned at feasible poses)."""
    rng = np.random.default_rng(20)
    for pose in random_poses(crane, rng, 100, feasible=False):
        m = rng.uniform(0, crane.payload.max_mass_kg)
        com = rng.uniform(-0.2, 0.2, 3)
        extra = rng.normal(size=6) * 50
        t = crane.tensions(pose, m, com, extra)
        w = external_wrench(crane, pose, Load.of(crane, m, com, extra))
        scale = np.abs(w).max()
        np.testing.assert_allclose(crane.structure_matrix(pose) @ t + w, 0, atol=1e-10 * scale)


def test_home_is_symmetric_and_feasible(large: Crane) -> None:
    rep = large.feasibility(large.home)
    assert rep.feasible and not rep.slack and not rep.overloaded
    np.testing.assert_allclose(rep.tensions, rep.tensions[0], rtol=1e-12)
    # vertical balance by hand: six equal tensions times the vertical direction cosine hold M g
    u = large.cable_vectors(large.home)
    uz = -u[0, 2] / np.linalg.norm(u[0])
    assert rep.tensions[0] * 6 * uz == pytest.approx(large.platform.mass_kg * 9.80665, rel=1e-9)


def test_infeasible_cases_are_named(large: Crane) -> None:
    # attachment points on the upper plane: flagged (too close; W singular or tensions blow up)
    on_plane = robocrane.pose_from_xyzrpy(0, 0, 0.0)
    rep = large.feasibility(on_plane)
    assert not rep.feasible
    assert set(rep.too_close) == set(range(6))
    assert rep.problems()
    # far lateral: the cables on the far side go slack and are named
    lateral = robocrane.pose_from_xyzrpy(2.2, 0.0, 3.0)
    rep = large.feasibility(lateral)
    assert not rep.feasible and rep.slack
    assert rep.limiting_cable in {i for i, _ in rep.slack}
    assert all(rep.tensions[i] < large.cables.t_min_n for i, _ in rep.slack)
    d = rep.as_dict()
    assert d["limiting_cable"] == rep.limiting_cable + 1
    assert {s["cable"] for s in d["slack"]} == {i + 1 for i, _ in rep.slack}
    # overload: the rated payload hung far off centre
    rep = large.feasibility(large.home, 855.0, (0.0, 0.0, 0.0), (0, 0, 40000.0, 0, 0, 0))
    assert rep.overloaded and not rep.feasible


def test_singular_pose_raises(large: Crane) -> None:
    # all attachment points in the exit plane: every cable horizontal, nothing holds weight
    with pytest.raises(SingularConfigurationError):
        large.tensions(robocrane.pose_from_xyzrpy(0, 0, 0.0))
    with pytest.raises(RobocraneError):
        large.tensions(large.home, payload_mass=-1.0)


def test_stiffness_matches_finite_differences(crane: Crane) -> None:
    """K against −∂(net wrench)/∂ξ with elastic cables of fixed unstretched length.

    Central differences with ε = 1e-6 on a wrench of ~1e4 N: truncation is
    negligible and rounding is ~1e-16·1e4/1e-6 = 1e-6 N/m; compare to 1e-5 of |K|.
    """
    rng = np.random.default_rng(21)
    ea = crane.cables.ea_n
    eps = 1e-6
    for pose in random_poses(crane, rng, 10):
        m, com = 0.5 * crane.payload.max_mass_kg, rng.uniform(-0.1, 0.1, 3)
        t0 = crane.tensions(pose, m, com)
        lam = crane.cable_lengths(pose) * ea / (ea + t0)

        def net(p: np.ndarray, lam: np.ndarray = lam, m: float = m,
                com: np.ndarray = com) -> np.ndarray:
            t = ea * (crane.cable_lengths(p) - lam) / lam
            return crane.structure_matrix(p) @ t + external_wrench(crane, p, Load.of(crane, m, com))

        np.testing.assert_allclose(net(pose), 0, atol=1e-8 * np.abs(t0).max())
        k_fd = np.empty((6, 6))
        for j in range(6):
            e = np.zeros(6)
            e[j] = eps
            diff = net(integrate_twist(pose, e)) - net(integrate_twist(pose, -e))
            k_fd[:, j] = -diff / (2 * eps)
        k = crane.stiffness(pose, m, com)
        np.testing.assert_allclose(k, k_fd, atol=1e-5 * np.abs(k).max())


def _mjcf(crane: Crane, payload_mass: float, payload_com: np.ndarray) -> str:
    world = "".join(f'<site name="a{i}" pos="{a[0]} {a[1]} {a[2]}" size="0.01"/>'
                    for i, a in enumerate(crane.base_points))
    plat = "".join(f'<site name="b{i}" pos="{b[0]} {b[1]} {b[2]}" size="0.01"/>'
                   for i, b in enumerate(crane.platform_points))
    inert = crane.platform.inertia_kg_m2
    c = crane.platform.com_m
    payload = ""
    if payload_mass > 0:
        payload = (f'<body name="payload" pos="{payload_com[0]} {payload_com[1]} {payload_com[2]}">'
                   f'<inertial pos="0 0 0" mass="{payload_mass}" diaginertia="1 1 1"/></body>')
    tendons = "".join(f'<spatial name="c{i}"><site site="a{i}"/><site site="b{i}"/></spatial>'
                      for i in range(6))
    g = crane.gravity
    return f"""<mujoco><option gravity="{g[0]} {g[1]} {g[2]}"/>
<worldbody>{world}<body name="platform"><freejoint/>
<inertial pos="{c[0]} {c[1]} {c[2]}" mass="{crane.platform.mass_kg}"
 fullinertia="{inert[0, 0]} {inert[1, 1]} {inert[2, 2]} {inert[0, 1]} {inert[0, 2]} {inert[1, 2]}"/>
{plat}{payload}</body></worldbody><tendon>{tendons}</tendon></mujoco>"""


def test_against_mujoco_tendons(crane: Crane) -> None:
    """MuJoCo as an independent reference: tendon lengths, and tensions from its tendon
    Jacobian and gravity force (``J_tᵀ·t = −qfrc_bias`` at rest). Tolerances: lengths
    1e-10 m (both exact), tensions 1e-7 relative (two different linear solves)."""
    rng = np.random.default_rng(22)
    m, com = 0.3 * crane.payload.max_mass_kg, np.array([0.05, -0.03, 0.2])
    model = mujoco.MjModel.from_xml_string(_mjcf(crane, m, com))
    data = mujoco.MjData(model)
    for pose in random_poses(crane, rng, 50, payload_mass=m):
        q = pin.Quaternion(pose[:3, :3]).coeffs()  # xyzw
        data.qpos[:3] = pose[:3, 3]
        data.qpos[3:] = [q[3], q[0], q[1], q[2]]  # MuJoCo is wxyz
        data.qvel[:] = 0
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.ten_length, crane.cable_lengths(pose), atol=1e-10)
        jt = np.asarray(data.ten_J).reshape(6, model.nv)
        t_mj = np.linalg.solve(jt.T, -data.qfrc_bias)
        np.testing.assert_allclose(t_mj, crane.tensions(pose, m, com), rtol=1e-7)


def test_tension_jacobian_matches_finite_differences(crane: Crane) -> None:
    """∂t/∂ξ against central differences of the unique statics tensions (rigid cables).

    ε = 1e-6 m/rad on tensions of ~1e3 N: rounding ~1e-16·1e3/1e-6 ≈ 1e-7 N per unit;
    compare to 1e-6 of the largest entry."""
    from robocrane.statics import Load, tension_jacobian

    rng = np.random.default_rng(23)
    eps = 1e-6
    for pose in random_poses(crane, rng, 10):
        m, com = 0.4 * crane.payload.max_mass_kg, rng.uniform(-0.1, 0.1, 3)
        t, jac = tension_jacobian(crane, pose, Load.of(crane, m, com))
        np.testing.assert_allclose(t, crane.tensions(pose, m, com), rtol=1e-12)
        fd = np.empty((6, 6))
        for j in range(6):
            e = np.zeros(6)
            e[j] = eps
            fd[:, j] = (crane.tensions(integrate_twist(pose, e), m, com)
                        - crane.tensions(integrate_twist(pose, -e), m, com)) / (2 * eps)
        np.testing.assert_allclose(jac, fd, atol=1e-6 * np.abs(jac).max())
