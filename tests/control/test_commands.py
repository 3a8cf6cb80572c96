"""Operator twist per command frame: integrating it reproduces the seed's composition rules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robocrane.control.core.decide import operator_twist
from robocrane.control.modes import FRAME_NAMES
from robocrane.poses import compose_increment, integrate_twist, pose_error, pose_from_xyzrpy

TOOL = pose_from_xyzrpy(1.2, 0.0, 0.6, 0.0, math.pi / 2, 0.0)


@pytest.mark.parametrize("frame", range(4), ids=FRAME_NAMES)
def test_twist_matches_composition(frame: int) -> None:
    """Over a short step dt, integrating ξ equals composing ΔT(a·rate·limits·dt) in the frame.

    The composition is exact and the twist is its first-order rate, so the error
    is O(dt²): with dt = 1e-4 s and speeds ~0.1, below 1e-9."""
    rng = np.random.default_rng(30)
    dt = 1e-4
    for _ in range(50):
        pose = pose_from_xyzrpy(*(rng.uniform(-0.5, 0.5, 3) + np.array([0, 0, 3])),
                                *rng.uniform(-0.3, 0.3, 3))
        axes = rng.uniform(-1, 1, 6)
        rate, v_max, w_max = 0.7, 0.1, 0.2
        xi = np.empty(6)
        operator_twist(axes, rate, v_max, w_max, frame, pose, TOOL, xi)
        inc = np.concatenate([axes[:3] * rate * v_max, axes[3:] * rate * w_max]) * dt
        # the composition's ΔT is a pure screw: exp of the increment in that frame
        d = np.eye(4)
        from robocrane.poses import exp_so3

        d[:3, :3] = exp_so3(inc[3:])
        d[:3, 3] = inc[:3]
        want = compose_increment(pose, d, FRAME_NAMES[frame], TOOL)  # type: ignore[arg-type]
        got = integrate_twist(pose, xi, dt)
        dp, dr = pose_error(got, want)
        assert dp < 1e-9 and dr < 1e-9


def test_inputs_are_clipped_and_rate_scales() -> None:
    pose = pose_from_xyzrpy(0, 0, 3)
    xi = np.empty(6)
    operator_twist(np.array([5.0, 0, 0, 0, 0, -7.0]), 0.5, 0.1, 0.2, 1, pose, TOOL, xi)
    np.testing.assert_allclose(xi, [0.05, 0, 0, 0, 0, -0.1])
    operator_twist(np.ones(6), 0.0, 0.1, 0.2, 0, pose, TOOL, xi)
    np.testing.assert_allclose(xi, 0)
