"""The winch profile generator (ruckig): limits, phase synchronisation, errors, reset and
bound storage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robocrane.control.core.shape import (
    PROFILE_ERROR,
    PROFILE_FINISHED,
    PROFILE_OK,
    WinchProfiles,
)
from robocrane.errors import RobocraneError
from robocrane.model import load_crane

DT = 0.001


@pytest.fixture(scope="module")
def crane():  # type: ignore[no-untyped-def]
    return load_crane("nist-large")


def _targets(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A wandering target: smooth motion, steps, holds at rest and tiny speeds."""
    rng = np.random.default_rng(seed)
    base = np.linspace(10.0, 11.0, 6)
    t = np.arange(n) * DT
    pos = base + 0.05 * np.sin(2.0 * np.pi * 0.4 * t[:, None] + np.arange(6))
    vel = 0.05 * 2.0 * np.pi * 0.4 * np.cos(2.0 * np.pi * 0.4 * t[:, None] + np.arange(6))
    pos[n // 3: n // 3 + 200] = pos[n // 3]  # a hold at rest
    vel[n // 3: n // 3 + 200] = 0.0
    pos[n // 2:] += 0.02 * rng.standard_normal(6)  # a step
    vel[2 * n // 3: 2 * n // 3 + 50] = 1e-12 * rng.standard_normal((50, 6))  # ~zero speeds
    return pos, vel


def _run(gen: WinchProfiles, pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, ...]:
    gen.reset(pos[0] - 0.01)
    n = len(pos)
    out_p, out_v, out_a = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    codes = np.empty(n, dtype=np.int64)
    for k in range(n):
        codes[k] = gen.update(pos[k], vel[k])
        out_p[k], out_v[k], out_a[k] = gen.position, gen.velocity, gen.acceleration
    return out_p, out_v, out_a, codes


def test_profiles_keep_the_model_limits_and_reach_the_target(crane) -> None:
    lim = crane.limits
    gen = WinchProfiles(crane, DT)
    pos, vel = _targets(3000, seed=1)
    p, v, a, codes = _run(gen, pos, vel)
    assert np.all(np.isin(codes, (PROFILE_OK, PROFILE_FINISHED)))
    eps = 1e-9
    assert np.abs(v).max() <= lim.cable_speed_m_s + eps
    assert np.abs(a).max() <= lim.cable_accel_m_s2 + eps
    jerk = np.abs(np.diff(a, axis=0)) / DT
    assert jerk.max() <= lim.cable_jerk_m_s3 * (1 + 1e-6)
    # the positions are the integral of the speeds (a trajectory, not jumps)
    assert np.abs(np.diff(p, axis=0)).max() <= lim.cable_speed_m_s * DT + eps
    # a fixed target is reached and held (finished)
    gen.reset(np.full(6, 10.0))
    goal = 10.0 + np.array([0.01, -0.02, 0.005, 0.0, 0.015, -0.01])
    code = PROFILE_OK
    for _ in range(5000):
        code = gen.update(goal, np.zeros(6))
        if code == PROFILE_FINISHED:
            break
    assert code == PROFILE_FINISHED
    np.testing.assert_allclose(gen.position, goal, atol=1e-12)
    assert gen.calculation_us >= 0.0


def test_phase_synchronisation_keeps_the_winches_in_ratio(crane) -> None:
    """From rest to rest, the six cables move in proportion: the platform keeps its path."""
    gen = WinchProfiles(crane, DT)
    start = np.full(6, 10.0)
    delta = np.array([0.04, -0.02, 0.01, 0.03, -0.035, 0.005])
    gen.reset(start)
    for _ in range(3000):
        code = gen.update(start + delta, np.zeros(6))
        moved = gen.position - start
        s = moved[0] / delta[0]
        np.testing.assert_allclose(moved, s * delta, atol=1e-12)
        if code == PROFILE_FINISHED:
            break
    assert code == PROFILE_FINISHED


def test_a_rejected_input_holds_the_set_points(crane) -> None:
    gen = WinchProfiles(crane, DT)
    gen.reset(np.full(6, 10.0))
    for _ in range(20):
        assert gen.update(np.full(6, 10.1), np.zeros(6)) == PROFILE_OK
    held = (gen.position.copy(), gen.velocity.copy(), gen.acceleration.copy())
    bad = np.full(6, 10.1)
    bad[3] = math.nan
    assert gen.update(bad, np.zeros(6)) == PROFILE_ERROR
    assert gen.update(np.full(6, 10.1), np.array([0, 0, math.inf, 0, 0, 0])) == PROFILE_ERROR
    for x, y in zip(held, (gen.position, gen.velocity, gen.acceleration), strict=True):
        assert np.array_equal(x, y)
    # and it goes on from where it held
    assert gen.update(np.full(6, 10.1), np.zeros(6)) == PROFILE_OK
    assert np.all(gen.position > held[0])


def test_reset_starts_at_rest(crane) -> None:
    gen = WinchProfiles(crane, DT)
    gen.reset(np.full(6, 10.0))
    for _ in range(50):
        gen.update(np.full(6, 10.2), np.full(6, 0.1))
    assert np.abs(gen.velocity).max() > 0
    gen.reset(np.full(6, 9.0))
    assert np.array_equal(gen.position, np.full(6, 9.0))
    assert not gen.velocity.any() and not gen.acceleration.any()
    gen.update(np.full(6, 9.0), np.zeros(6))
    assert np.array_equal(gen.position, np.full(6, 9.0))


def test_bound_storage_and_targets(crane) -> None:
    """The controller's way: state and targets are its arrays; advance() reads them."""
    state = np.zeros(22)[2:20]
    setpoints = (state[0:6], state[6:12], state[12:18])
    tp, tv = np.full(6, 10.05), np.zeros(6)
    gen = WinchProfiles(crane, DT, setpoints=setpoints, targets=(tp, tv))
    gen.reset(np.full(6, 10.0))
    assert gen.advance() == PROFILE_OK
    assert np.shares_memory(gen.position, state) and state[0] > 10.0
    assert np.array_equal(state[6:12], gen.velocity)
    tp[:] = 10.0  # the next cycle sees the new contents
    ref = WinchProfiles(crane, DT)
    ref.reset(np.full(6, 10.0))
    ref.update(np.full(6, 10.05), tv)
    ref.update(np.full(6, 10.0), tv)
    gen.advance()
    assert np.array_equal(gen.position, ref.position)
    with pytest.raises(RobocraneError, match="C-contiguous float64"):
        WinchProfiles(crane, DT, setpoints=(np.zeros(6, dtype=np.float32), np.zeros(6),
                                            np.zeros(6)))
    with pytest.raises(RobocraneError, match="C-contiguous float64"):
        WinchProfiles(crane, DT, targets=(np.zeros(12)[::2], np.zeros(6)))
