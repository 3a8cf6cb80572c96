"""A cable paid out beyond the geometry goes slack; the platform settles on five."""

from __future__ import annotations

import numpy as np
import pytest

import robocrane
from robocrane.crane import Crane
from robocrane.poses import pose_error

from .helpers import command_lengths, damped_options, elastic_equilibrium

pytest.importorskip("mujoco")
from robocrane.sim import SimulatedCrane


def _near_slack_pose(crane: Crane, cable: int, payout_m: float) -> np.ndarray:
    """The six-cable pose with ``cable`` paid out by ``payout_m`` from home."""
    lengths = crane.cable_lengths(crane.home)
    lengths[cable] += payout_m
    return crane.forward_kinematics(lengths, crane.home).pose


@pytest.mark.parametrize(("model", "cable", "start_m"),
                         [("nist-large", 0, 0.70), ("nist-large", 3, 0.70),
                          ("nist-mobile", 2, 0.28)])
def test_paying_out_one_cable_makes_it_slack(model: str, cable: int, start_m: float) -> None:
    """From a pose where ``cable`` is lightly loaded, paying it out 0.2 m more
    passes the point where statics needs it to push (0.82 m from home for the
    large crane, 0.33 m for the mobile one): it goes slack (exactly zero tension)
    and the platform settles at the elastic five-cable equilibrium of the other
    cables' unstretched lengths, found independently by Newton's method on the
    statics. Tolerance 0.1 mm / 0.1 mrad: what is left of the swing after 15 s
    of air drag (the rigid-body solution itself converges to 1e-8 N)."""
    crane = robocrane.load_crane(model)
    start = _near_slack_pose(crane, cable, start_m)
    t_start = crane.tensions(start, 0.0)
    assert 0.0 < t_start[cable] < 0.3 * t_start.max()
    sim = SimulatedCrane(crane, pose=start, payload_mass=0.0, options=damped_options(crane))
    delta = np.zeros(6)
    delta[cable] = 0.2
    command_lengths(sim, delta, v_m_s=0.05, a_m_s2=0.2)
    sim.advance_to(15.0)
    t = sim.tensions()
    assert t[cable] == 0.0
    assert np.all(np.delete(t, cable) > 0.0)
    lam = sim.unstretched_lengths()
    assert sim.cable_lengths()[cable] < lam[cable] - 0.05  # well slack, not just touching
    ref = elastic_equilibrium(crane, lam, sim.pose(), slack=(cable,))
    dp, dr = pose_error(ref, sim.pose())
    assert dp < 1e-4 and dr < 1e-4, (dp, dr)
    # the slack cable's load cell reads its offset (0 V in the default channel map)
    volts = sim.analog.read(np.zeros(16))
    assert volts[1 + cable] == 0.0
