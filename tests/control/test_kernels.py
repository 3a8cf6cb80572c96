"""The controller's compiled kernels against the library's statics."""

from __future__ import annotations

import numpy as np

from robocrane.control.clearance import ClearanceModel
from robocrane.control.core.check import CHECK_WORKSPACE, check_step
from robocrane.control.core.statics import STATE_OK, STATICS_WORKSPACE, tension_state
from robocrane.crane import Crane
from robocrane.poses import integrate_twist
from robocrane.statics import Load, tension_jacobian

from ..conftest import random_poses


def _loads(crane: Crane, m: float, com: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.array([crane.platform.mass_kg, m]), np.vstack([crane.platform.com_m, com])


def test_tension_state_matches_statics(crane: Crane) -> None:
    rng = np.random.default_rng(40)
    m, com = 200.0 if crane.name == "nist-large" else 20.0, np.array([0.05, 0.0, 0.3])
    masses, coms = _loads(crane, m, com)
    w, lengths, t, jac, ws = (np.empty((6, 6)), np.empty(6), np.empty(6), np.empty((6, 6)),
                              np.empty(STATICS_WORKSPACE))
    for pose in random_poses(crane, rng, 20):
        st = tension_state(pose, crane.base_points, crane.platform_points, crane.gravity, masses,
                           coms, np.zeros(6), w, lengths, t, jac, ws)
        t_ref, j_ref = tension_jacobian(crane, pose, Load.of(crane, m, com))
        assert st == STATE_OK
        np.testing.assert_allclose(t, t_ref, rtol=1e-10)
        np.testing.assert_allclose(jac, j_ref, rtol=1e-9, atol=1e-9 * np.abs(j_ref).max())
        np.testing.assert_allclose(w, crane.structure_matrix(pose))


def test_check_step_never_accepts_an_infeasible_pose(large: Crane) -> None:
    """Random large steps from feasible poses: whatever fraction is taken is exactly feasible."""
    rng = np.random.default_rng(41)
    masses, coms = _loads(large, 400.0, np.zeros(3))
    n, d = large.upper_plane()
    out_pose, out_t, ws = np.empty((4, 4)), np.empty(6), np.empty(CHECK_WORKSPACE)
    full = shortened = 0
    for pose in random_poses(large, rng, 200, payload_mass=400.0):
        xi = rng.normal(size=6) * np.array([2.0, 2.0, 2.0, 0.6, 0.6, 0.6])
        s = check_step(pose, xi, 1.0, large.base_points, large.platform_points, large.gravity,
                       masses, coms, np.zeros(6), large.cables.t_min_n, large.cables.t_max_n, n,
                       d, large.safety.min_plane_distance_m, 8, out_pose, out_t, ws)
        rep = large.feasibility(out_pose, 400.0)
        assert rep.feasible or s == 0.0
        full += s == 1.0
        shortened += 0.0 < s < 1.0
        if s > 0:
            np.testing.assert_allclose(out_pose, integrate_twist(pose, xi, s), atol=1e-12)
            np.testing.assert_allclose(out_t, rep.tensions, rtol=1e-9)
        else:
            np.testing.assert_array_equal(out_pose, pose)
    assert full > 0 and shortened > 0  # the test exercised both outcomes


def _broad_phase_reference(model: ClearanceModel, pose: np.ndarray) -> np.ndarray:
    """The sphere-vs-box broad phase written out in numpy (body × obstacle gaps)."""
    from robocrane.control.clearance import CABLE_SPHERES

    rot, p = pose[:3, :3], pose[:3, 3]
    exits = model.crane.base_points
    seg = p + model.crane.platform_points @ rot.T - exits
    centres = [p + rot @ b.local for b in model.bodies[: model._n_fixed]]
    radii = [b.radius for b in model.bodies[: model._n_fixed]]
    frac = (np.arange(CABLE_SPHERES) + 0.5) / CABLE_SPHERES
    for i in range(6):
        for f in frac:
            centres.append(exits[i] + f * seg[i])
            radii.append(np.linalg.norm(seg[i]) / (2 * CABLE_SPHERES))
    gaps = np.empty((len(centres), len(model.obstacles)))
    for k, (c, r) in enumerate(zip(centres, radii, strict=True)):
        for j, (_name, _geom, o_rot, o_pos, _r) in enumerate(model.obstacles):
            local = o_rot.T @ (c - o_pos)
            half = model._obs_half[j]
            gaps[k, j] = np.linalg.norm(np.maximum(np.abs(local) - half, 0.0)) - r
    nf = model._n_fixed
    return np.vstack([gaps[:nf], gaps[nf:].reshape(6, CABLE_SPHERES, -1).min(axis=1)])


def test_broad_phase_matches_numpy_reference(large: Crane) -> None:
    """The compiled broad phase equals a plain numpy evaluation on random poses, and the
    obstacle boxes are really reached (some gaps below the clearance horizon)."""

    from robocrane.control.clearance.kernels import broad_phase

    rng = np.random.default_rng(44)
    model = ClearanceModel(large, np.array([0.3, 0.3, 0.4]), np.array([0.0, 0.0, 0.5]))
    gaps = np.empty((len(model.bodies), len(model.obstacles)))
    near = 0
    for pose in random_poses(large, rng, 100, payload_mass=200.0):
        best = broad_phase(pose, large.base_points, large.platform_points, model._fixed_local,
                           model._fixed_radius, model._cable_frac, model._obs_pos,
                           model._obs_rot, model._obs_half, gaps)
        ref = _broad_phase_reference(model, pose)
        np.testing.assert_allclose(gaps, ref, rtol=1e-12, atol=1e-12)
        assert best == gaps.min()
        near += int(best <= model.horizon_m)
    assert near > 0


def test_tension_kernels_are_the_library_arithmetic_bit_for_bit() -> None:
    """One factorisation for seven right-hand sides and the register-held geometric
    stiffness give exactly what ``solve6`` and ``geometric_stiffness_into`` give."""
    from robocrane._kernels import geometric_stiffness_into, solve6, structure_into
    from robocrane.control.core.statics import (
        geometric_stiffness,
        lu6,
        lu6_solve,
        lu6_solve_columns,
    )

    rng = np.random.default_rng(42)
    a = rng.normal(size=(6, 3)) * 3.0
    for k in range(300):
        pose = np.eye(4)
        pose[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        pose[:3, 3] = rng.normal(size=3)
        b = rng.normal(size=(6, 3)) * 0.5
        if k % 10 == 0:
            b[k % 6] = 0.0  # exact zeros (signed zeros must match too)
        t = rng.normal(size=6) * 1000.0
        ref, got = np.empty((6, 6)), np.empty((6, 6))
        geometric_stiffness_into(pose, a, b, t, ref)
        geometric_stiffness(pose, a, b, t, got)
        assert np.array_equal(ref.view(np.int64), got.view(np.int64))
        w, lengths = np.empty((6, 6)), np.empty(6)
        structure_into(pose, a, b, w, lengths)
        rhs = rng.normal(size=(6, 6))
        work, x = np.empty((6, 7)), np.empty(6)
        ok = True
        for j in range(6):
            ok = solve6(w, rhs[:, j].copy(), x, work)
            ref[:, j] = x
        lu, piv = np.empty((6, 7)), np.empty(6)
        assert lu6(w, lu, piv) == ok
        if ok:
            cols = rhs.copy()
            lu6_solve_columns(lu, piv, cols)
            assert np.array_equal(ref.view(np.int64), cols.view(np.int64))
            y = rhs[:, 0].copy()
            lu6_solve(lu, piv, y, x)
            assert np.array_equal(ref[:, 0].view(np.int64), x.view(np.int64))


def test_gi_row_products_are_the_per_row_sums_bit_for_bit() -> None:
    """The solver's side-by-side row products equal its per-constraint dot products."""
    from robocrane.control.dualqp import _normal_dot, _row_dots, _row_squares

    rng = np.random.default_rng(43)
    n, m = 12, 42
    c = rng.normal(size=(m, n))
    c[rng.random(size=(m, n)) < 0.4] = 0.0
    x = rng.normal(size=n)
    out = np.empty(m)
    _row_dots(c, x, m, n, out)
    ref = np.array([_normal_dot(n + r, n, c, x) for r in range(m)])
    assert np.array_equal(ref.view(np.int64), out.view(np.int64))
    _row_squares(c, m, n, out)
    ref = np.array([_normal_dot(n + r, n, c, c[r]) for r in range(m)])
    assert np.array_equal(ref.view(np.int64), out.view(np.int64))


def test_view2d_is_the_reshaped_slice() -> None:
    """The compiled 2-D view: the slice's data, C order, writes through, keeps the buffer."""
    from numba import njit

    from robocrane.control.views import view2d

    @njit(cache=False)
    def views(buf: np.ndarray, off: int) -> tuple[np.ndarray, np.ndarray]:
        return view2d(buf, off, 3, 4), buf[off:off + 12].reshape((3, 4))

    buf = np.arange(40.0)
    got, ref = views(buf, 7)
    assert got.shape == (3, 4) and got.strides == ref.strides and got.flags.c_contiguous
    np.testing.assert_array_equal(got, ref)
    got[2, 1] = -1.0
    assert buf[7 + 9] == -1.0
    del buf
    assert got[0, 0] == 7.0  # the view keeps its buffer alive
