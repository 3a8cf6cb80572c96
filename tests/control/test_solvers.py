"""QP backends: profiles load and validate; all backends agree on QPs recorded from runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robocrane.apps.bench.control import violation
from robocrane.apps.simulate import simulate
from robocrane.control.controller import Controller
from robocrane.control.solvers import (
    BACKENDS,
    STATUS_OK,
    RebuildSolver,
    SolverProfileError,
    load_solver_profile,
    make_solver,
)
from robocrane.poses import pose_from_xyzrpy


@pytest.fixture(scope="module")
def recorded() -> list:
    """QPs recorded from a run that drives into the slack limit (active constraints)."""
    log: list = []

    def hook(ctl: Controller) -> None:
        ctl.qp_log = log

    simulate("nist-large", [(0.0, "button", "servo"), (0.0, "button", "rate-up"),
                            (0.0, "button", "rate-up"), (0.05, "input", [1, 0.3, 0, 0, 0, 0.2])],
             duration_s=1.5, payload_mass=100.0, start_pose=pose_from_xyzrpy(1.1, 0, 3.0),
             on_controller=hook)
    return log[::5]


@pytest.mark.slow
def test_backends_agree_on_recorded_qps(recorded: list) -> None:
    """Every backend solves every recorded QP; twists agree to 1e-5 m/s or rad/s (the OSQP
    and ProxQP tolerances are 1e-8 to 1e-9 on a QP whose damper rows are scaled by the
    limits' slow time constant), violations stay below 1e-6."""
    sols = {}
    for name in BACKENDS:
        s = make_solver(name)
        s.setup(*recorded[0])
        xs = []
        for qp in recorded:
            assert s.solve(*qp) == STATUS_OK
            assert violation(qp[2], qp[3], qp[4], s.x) < 1e-6
            xs.append(s.x.copy())
        sols[name] = np.array(xs)
    ref = sols["daqp"]
    scale = np.abs(ref[:, :6]).max()
    for name in BACKENDS:
        np.testing.assert_allclose(sols[name][:, :6], ref[:, :6], atol=1e-5)
    # the rebuilt-per-call baseline solves the same problems
    base = RebuildSolver("osqp", {"eps_abs": 1e-8, "eps_rel": 1e-8})
    base.setup(*recorded[0])
    for qp, x in zip(recorded[:20], ref[:20], strict=True):
        assert base.solve(*qp) == STATUS_OK
        np.testing.assert_allclose(base.x[:6], x[:6], atol=1e-4 * max(scale, 1e-3))
    # the run really had active tension constraints
    assert any(np.any(np.abs(qp[2][:6, :6] @ x[:6] - qp[3][12:18]) < 1e-9) for qp, x in
               zip(recorded, ref, strict=True))


def test_shipped_profiles_load() -> None:
    for name in BACKENDS:
        p = load_solver_profile(name)
        assert p.backend == name and p.settings


def test_bad_profiles(tmp_path: Path) -> None:
    bad = tmp_path / "x.toml"
    bad.write_text('name = "x"\nbackend = "cvxopt"\n')
    with pytest.raises(SolverProfileError, match="backend"):
        load_solver_profile(bad)
    bad.write_text('name = "x"\nbackend = "daqp"\n[settings]\nprimal_tolerance = 1e-9\n')
    with pytest.raises(SolverProfileError, match=r"settings\.primal_tolerance"):
        load_solver_profile(bad)
    bad.write_text('name = "x"\nbackend = "osqp"\n[settings]\neps_abs = -1.0\n')
    with pytest.raises(SolverProfileError, match="eps_abs"):
        load_solver_profile(bad)
    with pytest.raises(SolverProfileError, match="not found"):
        load_solver_profile(tmp_path / "missing.toml")


def _random_qp(rng: np.random.Generator, n: int, m: int) -> tuple[np.ndarray, ...]:
    """A strictly convex QP whose constraints are built around a known feasible point, with
    many of them tight at the unconstrained minimum (two-sided rows, bounds, absent sides)."""
    a = rng.normal(size=(n, n))
    h = a @ a.T + 0.1 * np.eye(n)
    g = rng.normal(size=n) * 5.0
    c = rng.normal(size=(m, n)) * rng.choice([1e-3, 1.0, 100.0], size=(m, 1))
    x0 = rng.normal(size=n) * 0.1
    v = np.concatenate([x0, c @ x0])
    width = rng.uniform(0.0, 1.0, size=n + m) * np.abs(v).max()
    lower = v - width
    upper = v + rng.uniform(0.0, 1.0, size=n + m) * np.abs(v).max()
    lower[rng.random(n + m) < 0.2] = -1e20
    upper[rng.random(n + m) < 0.2] = 1e20
    return h, g, c, lower, upper


def test_gi_matches_daqp_on_random_qps() -> None:
    """The in-house dual active set against DAQP on random QPs with many active constraints:
    same solution (the QPs are strictly convex, so it is unique) and no violation."""
    rng = np.random.default_rng(7)
    gi, daqp = make_solver("gi"), make_solver("daqp")
    worst_active = 0
    for _ in range(300):
        n, m = int(rng.integers(2, 13)), int(rng.integers(1, 50))
        qp = _random_qp(rng, n, m)
        gi.setup(*qp)
        daqp.setup(*qp)
        assert daqp.solve(*qp) == STATUS_OK
        assert gi.solve(*qp) == STATUS_OK
        assert violation(qp[2], qp[3], qp[4], gi.x) < 1e-8
        scale = max(1.0, np.abs(daqp.x).max())
        np.testing.assert_allclose(gi.x, daqp.x, atol=1e-7 * scale)
        worst_active = max(worst_active, int(gi.iws[0]))
    assert worst_active >= 6  # the problems really had many active constraints


def test_gi_reports_infeasible_and_non_convex() -> None:
    from robocrane.control.dualqp import GI_INFEASIBLE, GI_NOT_CONVEX, gi_solve

    h, g = np.eye(2), np.zeros(2)
    c = np.array([[1.0, 1.0], [1.0, 1.0]])
    lower = np.array([-1e20, -1e20, 1.0, -1e20])
    upper = np.array([1e20, 1e20, 1e20, 0.0])  # x1 + x2 >= 1 and <= 0
    s = make_solver("gi")
    s.setup(h, g, c, lower, upper)
    assert s.solve(h, g, c, lower, upper) != STATUS_OK
    assert gi_solve(h, g, c, lower, upper, np.zeros(2), s.ws, s.iws, s.settings)[0] \
        == GI_INFEASIBLE
    assert gi_solve(-h, g, c, lower, upper, np.zeros(2), s.ws, s.iws, s.settings)[0] \
        == GI_NOT_CONVEX


def test_fused_qp_path_equals_prepare_then_solve(recorded: list) -> None:
    """The controller's one-call QP stage (gi) gives the same QPs and twists as the
    two-call path (DAQP called from Python), to the solvers' own differences (~1e-10): the
    shaped twist follows the twist taken, so they do not stay bit for bit apart."""
    runs = {}
    for solver in ("gi", "daqp"):
        log: list = []

        def hook(ctl: Controller, log: list = log) -> None:
            ctl.qp_log = log

        tr = simulate("nist-large", [(0.0, "button", "servo"), (0.0, "button", "rate-up"),
                                     (0.05, "input", [1, 0.3, 0, 0, 0, 0.2])],
                      duration_s=1.0, payload_mass=100.0, solver=solver,
                      start_pose=pose_from_xyzrpy(0.8, 0, 3.0), on_controller=hook)
        runs[solver] = (tr, log)
    (tr_gi, log_gi), (tr_daqp, log_daqp) = runs["gi"], runs["daqp"]
    assert len(log_gi) == len(log_daqp) > 100
    for a, b in zip(log_gi, log_daqp, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(tr_gi.pose_cmd, tr_daqp.pose_cmd, atol=1e-9)
    assert np.ptp(tr_gi.pose_cmd[:, 0, 3]) > 1e-3  # the platform moved
