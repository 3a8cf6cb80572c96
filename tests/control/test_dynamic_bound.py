"""The dynamic tension bound the QP's tension limits keep: the tension accelerating the
loads within the platform's acceleration limits may add or take, against pinocchio's
spatial inertia, and on the simulated crane."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robocrane.control.core.statics import (
    STATICS_WORKSPACE,
    dynamic_tension_bound,
    tension_state,
)
from robocrane.crane import Crane
from tests.conftest import random_poses


def test_the_bound_is_w_inverse_times_the_spatial_inertia(crane: Crane) -> None:
    rng = np.random.default_rng(7)
    for pose in random_poses(crane, rng, 20):
        masses = np.array([crane.platform.mass_kg, rng.uniform(0, crane.payload.max_mass_kg)])
        coms = rng.uniform(-0.3, 0.3, (2, 3))
        inertias = np.empty((2, 3, 3))
        for k in range(2):
            a = rng.normal(size=(3, 3))
            inertias[k] = a @ a.T + np.eye(3)
        a_lin, a_ang = 0.3, 0.2
        w = np.empty((6, 6))
        ws = np.empty(STATICS_WORKSPACE)
        tension_state(pose, crane.base_points, crane.platform_points, crane.gravity, masses,
                      coms, np.zeros(6), w, np.empty(6), np.empty(6), np.empty((6, 6)), ws)
        x = np.empty((6, 6))
        out = np.empty(6)
        dynamic_tension_bound(pose, masses, coms, inertias, a_lin, a_ang, ws, x, out)
        # pinocchio: each body's spatial inertia at the platform origin in {P}, turned to {B}
        m_p = sum(pin.Inertia(float(masses[k]), coms[k], inertias[k]).matrix()
                  for k in range(2))
        rot = np.kron(np.eye(2), pose[:3, :3])
        m_b = rot @ m_p @ rot.T
        expected = np.linalg.solve(w, m_b)
        np.testing.assert_allclose(x, expected, rtol=1e-9, atol=1e-9)
        acc = np.array([a_lin] * 3 + [a_ang] * 3)
        np.testing.assert_allclose(out, np.abs(expected) @ acc, rtol=1e-12)
        # no acceleration within the limits needs more (corners of the box are the worst)
        for _ in range(50):
            a = rng.uniform(-1, 1, 6) * acc
            assert np.all(np.abs(expected @ a) <= out + 1e-9)


@pytest.mark.slow
def test_the_qp_keeps_the_bound_on_the_simulated_crane(large: Crane) -> None:
    """A push towards a low-tension edge at the rated payload: the controller's model
    keeps each cable above t_min + margin + its dynamic bound, and the true tensions
    stay above t_min while the platform brakes there."""
    from robocrane.apps.simulate import simulate
    from robocrane.poses import pose_from_xyzrpy

    bounds: list[np.ndarray] = []

    def hook(ctl) -> None:  # type: ignore[no-untyped-def]
        step = ctl.step
        q = ctl.cycle.pack.record("qp")

        def stepping():  # type: ignore[no-untyped-def]
            st = step()
            bounds.append(np.array(q["tensions"]) - np.array(q["t_dyn"]))
            return st

        ctl.step = stepping

    payload = large.payload.max_mass_kg
    tr = simulate(large, [(0.0, "button", "servo"), (0.0, "button", "rate:1"),
                          (0.1, "input", [1.0, 0.0, 0.0, 0.0, 0.0, 0.0])],
                  duration_s=8.0, payload_mass=payload, start_pose=pose_from_xyzrpy(0.6, 0, 3.0),
                  on_controller=hook)
    t_lo = large.cables.t_min_n + large.safety.tension_margin_n
    lowest = np.array(bounds)[100:].min()
    assert lowest > t_lo - 2.0  # (the damper's approach: within a newton or two)
    assert tr.tensions.min() >= large.cables.t_min_n
    assert not any(tr.status.fault)
    assert tr.pose[-1, 0, 3] > 0.3  # it did move out towards the edge


def test_a_goto_outside_the_kept_band_is_refused(large: Crane) -> None:
    """A target whose static tensions are within the limits but not within the band the
    QP keeps there (margin and dynamic bound) is refused with the figures: the move
    could never arrive."""
    from robocrane.apps.simulate import simulate
    from robocrane.poses import pose_from_xyzrpy

    ctls = []
    simulate(large, [(0.0, "button", "servo")], duration_s=0.01, payload_mass=100.0,
             on_controller=ctls.append)
    ctl = ctls[0]
    edge = pose_from_xyzrpy(1.1, 0.0, 3.0)
    assert large.feasibility(edge, 100.0).feasible
    lo, _hi = ctl.cycle.tension_band(edge)
    assert np.all(lo > large.cables.t_min_n + large.safety.tension_margin_n)
    assert not ctl.command("goto:1.1,0,3,0,0,0")
    assert "the controller keeps there" in ctl.refusal
    assert ctl.command("goto:0.5,0,3,0,0,0"), ctl.refusal
