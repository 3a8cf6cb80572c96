"""QP backends: profiles load and validate; all backends agree on QPs recorded from runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robocrane.control.bench import violation
from robocrane.control.controller import Controller
from robocrane.control.simulate import simulate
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
    """Every backend solves every recorded QP; twists agree to 1e-5 (the OSQP tolerance
    is 1e-7 and the QP is well conditioned), violations stay below 1e-6."""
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
        np.testing.assert_allclose(sols[name][:, :6], ref[:, :6], atol=1e-5 * max(scale, 1e-3))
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
