"""Obstacle clearance: the pair table's kernels, and the cycle's tracking against the
exact evaluation of every pair."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robocrane.control.clearance import ClearanceModel, kernels
from robocrane.crane import Crane
from robocrane.poses import integrate_twist, pose_from_xyzrpy

ROWS = 12
PAYLOAD_HALF = np.array([0.2, 0.2, 0.2])
PAYLOAD_CENTER = np.array([0.0, 0.0, -0.3])
ABOVE_TABLE = (0.6, -0.3, 4.72, 0.0, 0.0, 0.0)
"""Where the demo starts: the platform and cables within reach of the work table."""


def _table(n: int) -> tuple[np.ndarray, ...]:
    return (np.full(n, np.inf), np.zeros((n, 6)), np.full(n, np.inf),
            np.zeros((n, 4), dtype=np.int64), np.zeros(n, dtype=np.int64))


def test_advance_predicts_only_evaluated_candidates_and_picks_new_then_oldest() -> None:
    dist, grad, gap, state, pick = _table(6)
    exact = dist.copy()
    credit = np.zeros(1, dtype=np.int64)
    rng = np.random.default_rng(7)
    grad[:] = rng.normal(size=(6, 6))
    dist[:] = exact[:] = [0.3, 0.2, 0.4, 0.1, 0.5, 0.6]
    gap[:] = [0.25, 0.15, 0.35, 0.05, 0.45, 0.02]
    # pairs 0-2 evaluated (ages 3, 5, 1), 3 and 4 new candidates, 5 not a candidate
    state[:, kernels.PAIR_CANDIDATE] = [1, 1, 1, 1, 1, 0]
    state[:, kernels.PAIR_VALID] = [1, 1, 1, 0, 0, 0]
    state[:, kernels.PAIR_AGE] = [3, 5, 1, 0, 0, 9]
    xi = rng.normal(size=6)
    before = dist.copy()
    nothing_rests = (0.0, math.inf)  # reach per cycle, rest above

    def advance(every: int, urgent: float, reach_band: tuple[float, float] = nothing_rests,
                dt: float = 0.001) -> list[int]:
        n = kernels.clearance_advance(dist, exact, grad, gap, state, xi, dt, every,
                                      *reach_band, urgent, pick, credit)
        return pick[:n].tolist()

    picked = advance(2, -1.0)
    moved = before + 0.001 * (grad @ xi)
    np.testing.assert_allclose(dist[:3], moved[:3], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(dist[3:], before[3:])
    np.testing.assert_array_equal(state[:, kernels.PAIR_AGE], [4, 6, 2, 0, 0, 9])
    # nothing urgent (threshold below every gap): five pairs due every two cycles, so
    # two now (one owed): the new pairs, the smaller bounding gap first
    assert picked == [3, 4] and credit[0] == 1
    # urgent: new pairs within 0.3 m (pair 3); then three due: the other new pair, then
    # the oldest evaluated ones
    assert advance(2, 0.3) == [3, 4, 1, 0] and credit[0] == 0
    state[:, kernels.PAIR_VALID] = [1, 1, 1, 1, 1, 0]
    state[:, kernels.PAIR_AGE] = [2, 7, 7, 1, 0, 0]
    # oldest first, lower index on ties; none new
    assert advance(1, math.inf, dt=0.0) == [1, 2, 0, 3, 4]
    # a pair rests while its body cannot come within the band (and margin) before its
    # next evaluation: 0.6 m − 0.01 m/cycle · age 4 is above 0.5 m
    exact[0] = 0.6
    assert advance(1, math.inf, (0.01, 0.5), 0.0) == [1, 2, 3, 4]
    state[0, kernels.PAIR_AGE] = 10  # 0.6 − 0.01 · 11: it could be
    picked = advance(1, math.inf, (0.01, 0.5), 0.0)
    # due again, but it has mattered for one cycle only: the others go first
    assert picked == [1, 2, 3, 4, 0]


def test_gather_orders_closest_first_with_ties_by_index_and_drops_the_rest() -> None:
    dist, grad, _gap, state, _pick = _table(7)
    dist[:] = [0.3, 0.1, 0.3, 0.7, 0.05, math.inf, 0.2]
    grad[:, 0] = np.arange(7)
    state[:, kernels.PAIR_CANDIDATE] = [1, 1, 1, 1, 1, 1, 1]
    state[:, kernels.PAIR_VALID] = [1, 1, 1, 1, 1, 1, 1]
    state[:, kernels.PAIR_ACTIVE] = [1, 1, 1, 1, 1, 1, 0]
    g_out, d_out, which = np.zeros((4, 6)), np.zeros(4), np.zeros(7, dtype=np.int64)
    k = kernels.clearance_gather(dist, grad, state, 0.5, g_out, d_out, which)
    # pair 6 is not active, 3 is beyond the horizon, 5 degenerate
    assert k == 4
    assert list(which[:k]) == [4, 1, 0, 2]
    np.testing.assert_array_equal(d_out, [0.05, 0.1, 0.3, 0.3])
    np.testing.assert_array_equal(g_out[:, 0], [4, 1, 0, 2])
    k = kernels.clearance_gather(dist, grad, state, 0.5, np.zeros((ROWS, 6)), np.zeros(ROWS),
                                 which)
    assert k == 4  # fewer pairs than rows


def test_discover_forgets_a_pair_that_leaves_the_horizon() -> None:
    """A pair that drops out and comes back has no distance (and fills no row) until it
    is evaluated again."""
    dist, grad, gap, state, _pick = _table(4)
    state[:, kernels.PAIR_CANDIDATE] = 1
    state[:, kernels.PAIR_VALID] = 1
    state[:, kernels.PAIR_ACTIVE] = 1
    dist[:] = [0.1, 0.2, 0.3, 0.4]
    body_gap = np.array([[0.05, 0.9], [0.1, 0.2]])  # pair 1 beyond the horizon
    assert kernels.clearance_discover(body_gap, 0.5, gap, state) == 3
    np.testing.assert_array_equal(state[:, kernels.PAIR_CANDIDATE], [1, 0, 1, 1])
    np.testing.assert_array_equal(state[:, kernels.PAIR_VALID], [1, 0, 1, 1])
    body_gap[0, 1] = 0.3  # back
    assert kernels.clearance_discover(body_gap, 0.5, gap, state) == 4
    np.testing.assert_array_equal(state[:, kernels.PAIR_VALID], [1, 0, 1, 1])
    np.testing.assert_array_equal(state[:, kernels.PAIR_ACTIVE], [1, 0, 1, 1])
    np.testing.assert_array_equal(gap, [0.05, 0.3, 0.1, 0.2])
    which = np.zeros(4, dtype=np.int64)
    k = kernels.clearance_gather(dist, grad, state, 0.5, np.zeros((4, 6)), np.zeros(4), which)
    assert k == 3 and 1 not in which[:k].tolist()


def _model(crane: Crane, every: int) -> ClearanceModel:
    return ClearanceModel(crane, PAYLOAD_HALF, PAYLOAD_CENTER, every=every, period_s=0.001)


def _rows() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((ROWS, 6)), np.zeros(ROWS)


def test_close_pairs_names_the_pairs_closest_first(large: Crane) -> None:
    model = _model(large, 1)
    names: list[str] = []
    g, d = _rows()
    k = model.close_pairs(pose_from_xyzrpy(*ABOVE_TABLE), g, d, names)
    assert k >= 4 and len(names) == k
    assert np.all(np.diff(d[:k]) >= 0.0)
    assert names[0] == "platform / work-table"
    assert all(" / " in n for n in names)
    far = model.close_pairs(large.home, g, d)
    assert far == 0


def _exact_rows(model: ClearanceModel, pose: np.ndarray) -> dict[int, float]:
    g, d = _rows()
    k = model.close_pairs(pose, g, d)
    return dict(zip(model._all.which[:k].tolist(), d[:k].tolist(), strict=True))


def test_track_spreads_and_rests_the_evaluations_and_follows_the_exact_distances(
        large: Crane) -> None:
    """Coming down onto the work table: after the first cycle (every pair at once) each
    cycle evaluates at most ceil(pairs/every) pairs; far pairs rest; every pair that
    could matter (within the band where the QP's damper can bind) is in the rows, is
    refreshed about every `every` cycles, and stays within the prediction's error of its
    exact distance."""
    every, d_safe, gamma = 10, 0.1, 0.1
    model = _model(large, every)
    exact_model = _model(large, 1)
    band = d_safe + model.reach_m / gamma
    evaluated: list[list[int]] = []
    real = model._evaluate

    def counting(t, p, pose, rest_above):  # type: ignore[no-untyped-def]
        evaluated[-1].append(p)
        real(t, p, pose, rest_above)

    model._evaluate = counting  # type: ignore[method-assign]
    pose = pose_from_xyzrpy(*ABOVE_TABLE)
    xi = np.array([0.03, -0.02, 0.06, 0.0, 0.0, 0.03])  # toward the table, turning
    g, d = _rows()
    t = model._tracked
    last: dict[int, int] = {}
    worst = 0.0
    in_band = 0
    for cycle in range(600):
        evaluated.append([])
        k = model.track(pose, xi, cycle, g, d, d_safe, gamma)
        exact = _exact_rows(exact_model, pose)
        n_cand = t.n_candidates
        if cycle == 0:
            assert sorted(evaluated[0]) == [int(p) for p in np.flatnonzero(t.state[:, 0])]
        else:
            assert len(evaluated[-1]) <= -(-n_cand // every)
        for p in evaluated[-1]:
            last[p] = cycle
        rows = dict(zip(t.which[:k].tolist(), d[:k].tolist(), strict=True))
        for p, dist in rows.items():
            assert p in exact
            worst = max(worst, abs(dist - exact[p]))
            # (several due at once share the budget: within the margin's two `every`)
            assert exact[p] > band or cycle - last[p] <= 2 * every
        for p, dist in exact.items():
            if dist <= band:
                in_band += 1
                assert p in rows
        pose = integrate_twist(pose, xi, 0.001)
    assert in_band > 100  # the platform came within the band
    assert 0.0 < worst < 2e-4, worst
    # far fewer evaluations than every candidate every `every` cycles
    assert sum(len(e) for e in evaluated[1:]) < 0.5 * n_cand * len(evaluated) / every


def test_track_evaluates_close_newcomers_at_once_and_starts_afresh_after_a_gap(
        large: Crane) -> None:
    every = 10
    model = _model(large, every)
    evaluated: list[int] = []
    real = model._evaluate

    def counting(t, p, pose, rest_above):  # type: ignore[no-untyped-def]
        evaluated.append(p)
        real(t, p, pose, rest_above)

    model._evaluate = counting  # type: ignore[method-assign]
    g, d = _rows()
    ge, de = _rows()
    xi = np.zeros(6)
    for cycle in range(every):  # far from every obstacle
        assert model.track(large.home, xi, cycle, g, d, 0.05, 0.1) == 0
    assert evaluated == []
    # the next discovery finds the pairs above the table, all new: those whose bounding
    # gap is within the clearance asked for (plus the deferral margin) are evaluated
    # now, and the budget's share of the others, smallest gap first
    pose = pose_from_xyzrpy(*ABOVE_TABLE)
    d_safe = 0.25
    k = model.track(pose, xi, every, g, d, d_safe, 0.1)
    t = model._tracked
    cand = np.flatnonzero(t.state[:, 0])
    band = d_safe + model.reach_m / 0.1
    urgent = [int(p) for p in cand if t.gap[p] <= band + model.defer_margin_m]
    rest = sorted((int(p) for p in cand if int(p) not in urgent), key=lambda p: t.gap[p])
    budget = len(cand) // every  # (nothing owed before: evaluations spread evenly)
    assert len(urgent) >= 3
    assert evaluated == urgent + rest[:budget]
    ke = model.close_pairs(pose, ge, de)
    exact = dict(zip(model._all.which[:ke].tolist(), de[:ke].tolist(), strict=True))
    rows = dict(zip(t.which[:k].tolist(), d[:k].tolist(), strict=True))
    for p, dist in rows.items():
        assert p in evaluated and dist == exact[p]
    for p in evaluated:  # those that matter are in the rows
        if exact.get(p, math.inf) <= band:
            assert p in rows
    # a skipped cycle: nothing predicted is trusted, every close pair is evaluated now
    # (with a clearance asked for beyond every pair, none rests: the rows are exact)
    evaluated.clear()
    pose = integrate_twist(pose, np.array([0.05, 0, 0, 0, 0, 0.02]), 0.02)
    k = model.track(pose, xi, every + 7, g, d, 1.0, 0.1)
    assert sorted(evaluated) == [int(p) for p in np.flatnonzero(t.state[:, 0])]
    ke = model.close_pairs(pose, ge, de)
    assert k == ke > 0
    np.testing.assert_array_equal(d[:k], de[:ke])
    np.testing.assert_array_equal(g[:k], ge[:ke])


@pytest.mark.parametrize("every", [0, -1])
def test_bad_schedule_is_refused(large: Crane, every: int) -> None:
    with pytest.raises(ValueError, match="every"):
        ClearanceModel(large, every=every)


@pytest.mark.parametrize("depth", [0.03, 0.0, -0.01], ids=["clear", "touching", "overlapping"])
def test_gradient_is_the_distance_rate_also_when_overlapping(large: Crane, depth: float) -> None:
    """The closest row's gradient against central differences of the exact distance
    along the three translations — above the work table, and sunk into it (a force-mode
    contact), where the witness points swap sides and the normal must not. (Not along
    rotations: a face resting on a face has a kink there — tilting either way brings an
    edge closer.)"""
    model = _model(large, 1)
    g, d = _rows()
    # the platform lowered (Z is down) until its closest pair is at ``depth``
    pose = pose_from_xyzrpy(*ABOVE_TABLE)
    k = model.close_pairs(pose, g, d)
    pose = integrate_twist(pose, np.array([0.0, 0.0, d[0] - depth, 0, 0, 0]), 1.0)
    k = model.close_pairs(pose, g, d)
    assert k and abs(d[0] - depth) < 2e-3
    which = model._all.which[:k].copy()
    h = 1e-5
    for j in range(3):
        e = np.zeros(6)
        e[j] = h
        rates = []
        for sign in (1.0, -1.0):
            gg, dd = _rows()
            kk = model.close_pairs(integrate_twist(pose, sign * e, 1.0), gg, dd)
            rows = dict(zip(model._all.which[:kk].tolist(), dd[:kk].tolist(), strict=True))
            rates.append(rows[int(which[0])])
        fd = (rates[0] - rates[1]) / (2 * h)
        assert g[0, j] == pytest.approx(fd, abs=1e-4), (j, g[0], fd)
