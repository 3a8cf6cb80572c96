"""The batched evaluator against the single-pose statics (robocrane.statics)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import robocrane
from robocrane.errors import RobocraneError
from robocrane.poses import poses_from_xyzrpy
from robocrane.studies import _kernel as K
from robocrane.studies import evaluate
from robocrane.studies.evaluate import SINGULAR, SLACK, TOO_CLOSE

from .conftest import ROOT, random_poses

# Tensions: both paths solve the same 6×6 system by partial pivoting; they differ
# by rounding of W (unnormalised columns, FMA, reciprocal back substitution) and of
# the rotation (branch-free sine/cosine), i.e. ~1e-15 × cond(W) relative. The
# issue's tolerance, 1e-9 relative to the largest tension, holds below cond ~1e5.
RTOL = 1e-9


def _compare(crane, q, res, payload=0.0, com=(0.0, 0.0, 0.0), wrench=None) -> int:
    """Check every pose against crane.feasibility; returns how many were singular."""
    poses = poses_from_xyzrpy(q) if q.ndim == 2 else q
    singular = 0
    for i, t in enumerate(poses):
        rep = crane.feasibility(t, payload, com, wrench)
        assert res.feasible[i] == rep.feasible, (i, rep.problems(), res.status[i])
        np.testing.assert_allclose(res.min_plane_distance[i], rep.plane_distances.min(),
                                   rtol=0, atol=1e-12)
        if not np.isfinite(rep.condition):
            singular += 1
            assert res.status[i] & SINGULAR
            assert np.all(np.isnan(res.tensions[i])) and res.min_margin[i] == -np.inf
            continue
        scale = np.abs(rep.tensions).max()
        np.testing.assert_allclose(res.tensions[i], rep.tensions, rtol=0, atol=RTOL * scale)
        np.testing.assert_allclose(res.min_margin[i], rep.min_margin, rtol=0, atol=RTOL * scale)
        # the same limiting cable, unless two margins tie to rounding
        lim = int(res.limiting_cable[i])
        assert lim == rep.limiting_cable or rep.margins[lim] - rep.min_margin <= RTOL * scale, i
        assert bool(res.status[i] & SLACK) == bool(rep.slack)
        assert bool(res.status[i] & TOO_CLOSE) == bool(rep.too_close)
        assert res.cond_bound[i] >= rep.condition * (1 - 1e-9)  # a true upper bound
    return singular


def test_random_poses_match_statics(crane) -> None:
    rng = np.random.default_rng(12345)
    q = random_poses(rng, 3000)
    res = evaluate(crane, q, 400.0, (0.1, -0.05, 0.5))
    _compare(crane, q, res, 400.0, (0.1, -0.05, 0.5))
    assert 0.05 < res.feasible.mean() < 0.95  # both kinds were tested


def test_matrix_input_and_wrench_match_statics(mobile) -> None:
    rng = np.random.default_rng(7)
    q = np.column_stack([rng.uniform(-1.1, 1.1, (800, 2)), rng.uniform(0.05, 2.2, 800),
                         rng.uniform(-0.6, 0.6, (800, 3))])
    t = poses_from_xyzrpy(q)
    wrench = (20.0, -10.0, 50.0, 3.0, -2.0, 1.0)
    res = evaluate(mobile, t, 50.0, (0.0, 0.02, 0.2), wrench=wrench, lengths=True)
    assert res.lengths is not None
    np.testing.assert_allclose(res.lengths, mobile.cable_lengths(t), rtol=0, atol=1e-12)
    assert evaluate(mobile, t[:3]).lengths is None
    _compare(mobile, t, res, 50.0, (0.0, 0.02, 0.2), wrench)
    same = evaluate(mobile, q, 50.0, (0.0, 0.02, 0.2), wrench=wrench, lengths=True)
    np.testing.assert_allclose(same.lengths, res.lengths, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(same.feasible, res.feasible)
    np.testing.assert_allclose(same.tensions, res.tensions, rtol=1e-12, atol=1e-9)


def test_default_payload_none(crane) -> None:
    q = np.array([[0.3, -0.2, 3.5, 0.05, 0.0, 0.1]])
    res = evaluate(crane, q, payload_mass=None)
    rep = crane.feasibility(poses_from_xyzrpy(q)[0], None)
    np.testing.assert_allclose(res.tensions[0], rep.tensions, rtol=1e-12)


def test_near_singular_poses_are_flagged_not_garbage(crane) -> None:
    # platform lifted into (and just below) the plane of the exit points: the cables
    # lie in the plane, W loses rank; and a half turn about z folds cables together
    rng = np.random.default_rng(3)
    z = np.concatenate([[0.0, 1e-12, 1e-9, 1e-6, 1e-3], rng.uniform(0, 0.05, 40)])
    q = np.zeros((z.size, 6))
    q[:, 2] = z
    q[:, :2] = rng.uniform(-0.5, 0.5, (z.size, 2))
    q[:5, :2] = 0.0
    res = evaluate(crane, q, exact_condition=True)
    singular = _compare(crane, q, res)
    assert singular >= 2
    assert not res.feasible.any()
    assert np.all(res.status[:5] & (SINGULAR | TOO_CLOSE))
    # condition numbers: exact where finite, and the flag follows statics' 1e12 limit
    assert np.all((res.condition > 1e12) <= ((res.status & SINGULAR) != 0))


def test_home_pose_symmetric(crane) -> None:
    res = evaluate(crane, crane.home[None])
    t = res.tensions[0]
    np.testing.assert_allclose(t, t.mean(), rtol=1e-12)  # six equal tensions
    # all six u_z are −h/L: Σ t·u_z + M·g = 0  →  t = M·g·L / (6·h)
    length = crane.cable_lengths(crane.home)[0]
    h = crane.home[2, 3]
    expected = crane.platform.mass_kg * 9.80665 * length / (6 * h)
    np.testing.assert_allclose(t, expected, rtol=1e-12)
    assert res.feasible[0] and res.status[0] == 0
    np.testing.assert_allclose(res.min_margin[0], expected - crane.cables.t_min_n, rtol=1e-12)


def test_attachment_points_on_upper_plane_infeasible(crane) -> None:
    res = evaluate(crane, np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]))
    assert not res.feasible[0]
    assert res.status[0] & TOO_CLOSE
    assert res.status[0] & SINGULAR  # every cable lies in the plane: no vertical support
    assert abs(res.min_plane_distance[0]) < 1e-12


def test_far_lateral_pose_names_slack_cable(crane) -> None:
    q = np.array([[2.0, 0.0, 3.0, 0.0, 0.0, 0.0]])
    res = evaluate(crane, q)
    rep = crane.feasibility(poses_from_xyzrpy(q)[0])
    assert not res.feasible[0] and res.status[0] & SLACK
    slack_cables = [i for i, _ in rep.slack]
    assert int(res.limiting_cable[0]) in slack_cables
    assert res.tensions[0, res.limiting_cable[0]] < crane.cables.t_min_n
    # cable 1 (A–D) runs to the far side (exit point at negative x) and goes slack
    assert slack_cables == [0] and int(res.limiting_cable[0]) == 0
    assert crane.base_points[0, 0] < 0


def test_wrench_set_is_worst_case(crane) -> None:
    rng = np.random.default_rng(11)
    q = random_poses(rng, 300, spread=0.5)
    ws = np.array([[300.0, 0, 0, 0, 0, 0], [0, -300.0, 0, 0, 0, 50.0]])
    res = evaluate(crane, q, 200.0, wrench_set=ws)
    base = evaluate(crane, q, 200.0)
    np.testing.assert_array_equal(res.tensions, base.tensions)
    for i in range(len(q)):
        reps = [crane.feasibility(poses_from_xyzrpy(q[i:i + 1])[0], 200.0, None, w)
                for w in (None, *ws)]
        assert res.feasible[i] == all(r.feasible for r in reps)
        finite = [r.min_margin for r in reps]
        np.testing.assert_allclose(res.min_margin[i], min(finite), rtol=1e-9, atol=1e-6)


def test_bad_input_raises(crane) -> None:
    with pytest.raises(RobocraneError):
        evaluate(crane, np.zeros((3, 5)))
    with pytest.raises(RobocraneError):
        evaluate(crane, np.full((2, 6), np.nan))
    with pytest.raises(RobocraneError):
        evaluate(crane, np.zeros((2, 6)), payload_mass=-1.0)
    with pytest.raises(RobocraneError):
        evaluate(crane, np.zeros((2, 6)), wrench_set=np.zeros((2, 5)))
    assert len(evaluate(crane, np.zeros((0, 6)))) == 0


def test_branch_free_sincos_matches_libm() -> None:
    from numba import njit

    from robocrane.studies._trig import sincos

    @njit
    def both(x, s, c):
        for i in range(x.size):
            s[i], c[i] = sincos(x[i])

    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-7, 7, 20000), rng.uniform(-1e4, 1e4, 2000),
                        np.arange(-8, 9) * np.pi / 4])
    s, c = np.empty_like(x), np.empty_like(x)
    both(x, s, c)
    # a few ulp of 1, growing with |x| as the reduction by π/2 loses bits of x
    tol = 4e-16 * np.maximum(1.0, np.abs(x) / 7.0)
    assert np.all(np.abs(s - np.sin(x)) <= tol)
    assert np.all(np.abs(c - np.cos(x)) <= tol)


def test_public_api() -> None:
    assert robocrane.studies.evaluate is evaluate  # type: ignore[attr-defined]


def _explicit_crane(crane):
    """The large crane with six distinct attachment points (no closed form applies)."""
    from robocrane.config import read_toml
    from robocrane.model import load_model_data

    data = read_toml(ROOT / "models" / "nist-large.toml")
    g = data["geometry"]
    for k in ("upper_half_side_m", "platform_half_side_m", "exit_offset_m"):
        g.pop(k)
    plat = crane.platform_points.copy()
    centre = plat.mean(axis=0)
    spread = np.array([[0.08, 0.0, 0.0], [-0.08, 0.0, 0.0]] * 3)  # split each vertex
    g["base_points_m"] = crane.base_points.tolist()
    g["platform_points_m"] = (centre + (plat - centre) + spread).tolist()
    return load_model_data(data, "<explicit>")


def test_general_elimination_matches_statics(crane) -> None:
    explicit = _explicit_crane(crane)
    from robocrane.studies.evaluate import pack

    assert pack(explicit)[K.C_PAIRED] == 0.0 and pack(crane)[K.C_PAIRED] == 1.0
    rng = np.random.default_rng(99)
    q = random_poses(rng, 1500)
    res = evaluate(explicit, q, 300.0, (0.0, 0.1, 0.4))
    _compare(explicit, q, res, 300.0, (0.0, 0.1, 0.4))


def test_closed_form_equals_general_elimination(crane) -> None:
    from robocrane.studies.evaluate import evaluate_raw, general, pack

    rng = np.random.default_rng(5)
    q = random_poses(rng, 20000)
    c = pack(crane, 855.0, (0.05, 0.0, 0.5), wrench=(100.0, -50.0, 20.0, 10.0, 0.0, -5.0))
    fast, slow = evaluate_raw(c, q), evaluate_raw(general(c), q)
    np.testing.assert_array_equal(fast[K.F_STATUS], slow[K.F_STATUS])
    ok = np.isfinite(slow[0])
    scale = np.abs(slow[:6, ok]).max(axis=0)
    assert np.all(np.abs(fast[:6, ok] - slow[:6, ok]) <= RTOL * scale)
    # the closed form hands the poses with cables near the platform plane to the general path
    from robocrane.studies import _paired

    raw = np.empty_like(fast)
    _paired.paired_poses(q, c, raw)
    assert 0 < np.mean(raw[K.F_STATUS] >= K.FALLBACK) < 0.05


@settings(max_examples=150, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.floats(-3.5, 3.5), st.floats(-3.5, 3.5), st.floats(0.0, 7.0),
                          st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-3.2, 3.2)),
                min_size=1, max_size=20),
       st.floats(0.0, 855.0))
def test_property_batch_equals_statics(crane, poses, payload) -> None:
    q = np.array(poses)
    _compare(crane, q, evaluate(crane, q, payload, (0.0, 0.0, 0.5)), payload, (0.0, 0.0, 0.5))
