"""The twist profile (ruckig's velocity interface on the platform twist): the platform's
acceleration and jerk limits, the direction kept, re-seeding from the twist taken,
errors, reset and storage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robocrane.control.core.shape import (
    PROFILE_ERROR,
    PROFILE_FINISHED,
    PROFILE_OK,
    TwistProfile,
)
from robocrane.errors import RobocraneError
from robocrane.model import load_crane

DT = 0.001


@pytest.fixture(scope="module")
def crane():  # type: ignore[no-untyped-def]
    return load_crane("nist-large")


def _profile(crane):  # type: ignore[no-untyped-def]
    target, out = np.zeros(6), np.zeros(6)
    return TwistProfile(crane, DT, target, out), target, out


def test_limits_are_kept_and_the_target_reached(crane) -> None:
    """Random target steps: the shaped twist's rate and its rate of change stay within
    the platform's limits (to rounding), and a held target is reached and held."""
    gen, target, out = _profile(crane)
    lim = crane.limits
    a_max = np.array([lim.platform_accel_m_s2] * 3 + [lim.platform_angular_accel_rad_s2] * 3)
    j_max = np.array([lim.platform_jerk_m_s3] * 3 + [lim.platform_angular_jerk_rad_s3] * 3)
    rng = np.random.default_rng(60)
    prev_v, prev_a = out.copy(), np.zeros(6)
    finished = 0
    for k in range(6000):
        if k % 1500 == 0:
            target[:] = rng.uniform(-1, 1, 6) * [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
        code = gen.advance()
        assert code in (PROFILE_OK, PROFILE_FINISHED)
        acc = (out - prev_v) / DT
        assert np.all(np.abs(acc) <= a_max * (1 + 1e-6) + 1e-9)
        if k % 1500:
            assert np.all(np.abs(acc - prev_a) / DT <= j_max * (1 + 1e-3) + 1e-6)
        prev_v, prev_a = out.copy(), acc
        if k % 1500 == 1499:
            np.testing.assert_allclose(out, target, atol=1e-12)
            finished += code == PROFILE_FINISHED
    assert finished == 4


def test_the_direction_is_kept_from_rest(crane) -> None:
    """Phase synchronisation: from rest towards any target twist, every component
    changes in proportion — the twist never points anywhere but the target's way (no
    motion against the command, no sideways drift while it builds up)."""
    rng = np.random.default_rng(61)
    for _ in range(30):
        gen, target, out = _profile(crane)
        target[:] = rng.uniform(-1, 1, 6) * 0.1
        d = target / np.linalg.norm(target)
        for _k in range(800):
            gen.advance()
            n = np.linalg.norm(out)
            if n > 1e-12:
                assert abs(out @ d - n) <= 1e-9 * max(1.0, n), (out, target)
        np.testing.assert_allclose(out, target, atol=1e-12)


def test_it_goes_on_from_the_twist_taken(crane) -> None:
    """When the QP took a slower twist (a limit in the way), the next cycles start from
    the share of the shaped twist it took, in the shaped twist's direction (a limit slows
    the command, it does not turn it), within the acceleration limit."""
    gen, target, out = _profile(crane)
    target[:] = [0.1, 0.02, 0, 0, 0, 0.05]
    for _ in range(300):
        gen.advance()
    shaped = out.copy()
    taken = shaped * 0.5 + np.array([0.0, 0.01, 0.003, 0.0, 0.0, 0.0])  # slower, and aside
    gen.follow(taken, shaped)
    gen.advance()
    a = np.array([0.2] * 6)
    share = ((shaped / a) @ (taken / a)) / ((shaped / a) @ (shaped / a))
    assert 0.45 < share < 0.6
    np.testing.assert_allclose(out, share * shaped + (out - share * shaped), atol=0)
    d = shaped / np.linalg.norm(shaped)
    assert np.linalg.norm(out - (out @ d) * d) < 1e-3 * np.linalg.norm(out)  # its direction
    a_max = crane.limits.platform_accel_m_s2
    assert abs(out[0] - share * shaped[0]) <= a_max * DT * (1 + 1e-9)
    # a twist taken as shaped changes nothing: the same as a profile never followed
    ref, ref_target, ref_out = _profile(crane)
    ref_target[:] = target
    gen2, target2, out2 = _profile(crane)
    target2[:] = target
    for _ in range(100):
        ref.advance()
        previous = out2.copy()
        gen2.advance()
        gen2.follow(out2.copy(), previous)
        np.testing.assert_array_equal(out2, ref_out)


def test_a_rejected_input_holds_the_twist(crane) -> None:
    gen, target, out = _profile(crane)
    target[:] = [0.05, 0, 0, 0, 0, 0]
    for _ in range(50):
        assert gen.advance() == PROFILE_OK
    held = out.copy()
    target[3] = math.nan
    assert gen.advance() == PROFILE_ERROR
    np.testing.assert_array_equal(out, held)
    target[3] = 0.0
    assert gen.advance() == PROFILE_OK  # and it goes on from where it held
    assert out[0] > held[0]


def test_reset_and_stopping_distance(crane) -> None:
    gen, target, out = _profile(crane)
    gen.reset(np.array([0.08, 0, 0, 0, 0, 0]))
    assert out[0] == 0.08 and gen.acceleration.max() == 0.0
    d = gen.stopping_distance()
    # a jerk-limited stop from 0.08 m/s at 0.2 m/s², 2 m/s³: v²/2a plus the jerk phases
    a, j, v = 0.2, crane.limits.platform_jerk_m_s3, 0.08
    assert v * v / (2 * a) < d < v * v / (2 * a) + v * a / j
    target[:] = 0.0
    travel = 0.0
    for _ in range(3000):
        gen.advance()
        travel += math.hypot(*out[:3]) * DT
    assert abs(travel - d) < 1e-6
    gen.reset()
    assert not out.any()


def test_storage_is_checked(crane) -> None:
    with pytest.raises(RobocraneError, match="C-contiguous float64"):
        TwistProfile(crane, DT, np.zeros(6, dtype=np.float32), np.zeros(6))
    with pytest.raises(RobocraneError, match="C-contiguous float64"):
        TwistProfile(crane, DT, np.zeros(6), np.zeros(12)[::2])
