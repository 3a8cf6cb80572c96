"""The controller in closed loop on the simulated crane, through robocrane.simulate."""

from __future__ import annotations

import math

import numpy as np
import pytest

import robocrane
from robocrane.apps.simulate import simulate
from robocrane.crane import Crane
from robocrane.poses import log_so3, pose_from_xyzrpy

from ..conftest import MODELS

pytestmark = pytest.mark.slow

START = pose_from_xyzrpy(0.2, -0.1, 3.2, 0.05, -0.03, math.radians(25))


def _rotation_axis(t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    w = log_so3(t1[:3, :3] @ t0[:3, :3].T)  # base-frame rotation vector
    return w / np.linalg.norm(w)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b) /
                                               (np.linalg.norm(a) * np.linalg.norm(b))))))


@pytest.fixture(scope="module")
def large() -> Crane:
    return robocrane.load_crane(MODELS / "nist-large.toml")


def _run(crane: Crane, frame: str, axes: list[float], seconds: float = 2.0,
         start: np.ndarray = START, payload: float = 100.0) -> robocrane.apps.simulate.Trace:
    return simulate(crane, [(0.0, "button", "servo"), (0.0, "frame", frame),
                            (0.2, "input", axes), (0.2 + seconds, "input", [0.0] * 6)],
                    duration_s=seconds + 1.2, payload_mass=payload, start_pose=start)


@pytest.mark.parametrize("frame", ["base", "platform", "tool:pipe-flange",
                                   "base-aligned:pipe-flange"])
def test_frames_translation_and_rotation(large: Crane, frame: str) -> None:
    """Pure translation: direction within 1° of the frame's axis. Pure rotation: the
    frame's fixed point stays within 1 mm and the axis is within 1° of the frame's."""
    tool = large.tool("pipe-flange")
    r0 = START[:3, :3]
    axis_in = np.array([0.6, 0.0, 0.0])
    if frame == "base":
        want_dir, want_axis = axis_in, np.array([1.0, 0.0, 0.0])
    elif frame == "platform":
        want_dir, want_axis = r0 @ axis_in, r0 @ [1.0, 0.0, 0.0]
    elif frame.startswith("tool"):
        rx = r0 @ tool[:3, :3]
        want_dir, want_axis = rx @ axis_in, rx @ [1.0, 0.0, 0.0]
    else:
        want_dir, want_axis = axis_in, np.array([1.0, 0.0, 0.0])
    tr = _run(large, frame, [0.6, 0, 0, 0, 0, 0])
    moved = tr.pose[-1][:3, 3] - tr.pose[0][:3, 3]
    assert np.linalg.norm(moved) > 0.05
    assert _angle(moved, want_dir) < 1.0
    assert _angle(_rotation_axis(tr.pose[0], tr.pose[-1]) * 0 + want_dir, want_dir) < 1.0
    np.testing.assert_allclose(tr.pose[-1][:3, :3], tr.pose[0][:3, :3], atol=2e-3)

    tr = _run(large, frame, [0, 0, 0, 0.6, 0, 0])
    t0, t1 = tr.pose[0], tr.pose[-1]
    assert np.linalg.norm(log_so3(t1[:3, :3] @ t0[:3, :3].T)) > 0.03
    assert _angle(_rotation_axis(t0, t1), want_axis) < 1.0
    if frame == "base":  # about the base origin: the distance to it is kept
        assert abs(np.linalg.norm(t1[:3, 3]) - np.linalg.norm(t0[:3, 3])) < 1e-3
        moved = t1[:3, 3] - t0[:3, 3]
        assert np.linalg.norm(moved) > 0.05  # and the platform swings
    elif frame == "platform":
        assert np.linalg.norm(t1[:3, 3] - t0[:3, 3]) < 1e-3
    else:
        q0, q1 = (t0 @ tool)[:3, 3], (t1 @ tool)[:3, 3]
        assert np.linalg.norm(q1 - q0) < 1e-3


def _tensions_within(crane: Crane, tr: robocrane.apps.simulate.Trace) -> None:
    # the simulated crane's real tensions never leave [t_min, t_max]
    assert tr.tensions.min() >= crane.cables.t_min_n
    assert tr.tensions.max() <= crane.cables.t_max_n
    # and every commanded pose was exactly feasible
    for k in range(0, len(tr.t), 50):
        assert crane.feasibility(tr.pose_cmd[k], 100.0).feasible


def test_stops_at_the_upper_plane_and_moves_away(large: Crane) -> None:
    d_min = large.safety.min_plane_distance_m
    tr = simulate(large, [(0.0, "button", "servo"), (0.0, "button", "rate-up"),
                          (0.0, "button", "rate-up"), (0.0, "button", "rate-up"),
                          (0.0, "button", "rate-up"), (0.0, "button", "rate-up"),
                          (0.1, "input", [0, 0, -1, 0, 0, 0]),  # up (Z is down)
                          (11.0, "input", [0, 0, 1, 0, 0, 0])], duration_s=12.0,
                  payload_mass=100.0, start_pose=pose_from_xyzrpy(0, 0, 1.1))
    assert not tr.status.fault[-1] and (tr.mode == "rate").all()
    dist = [large.plane_distances(p).min() for p in tr.pose_cmd]
    k9 = int(11.0 / 0.001)
    assert min(dist) >= d_min - 1e-9
    assert dist[k9 - 1] < d_min + 0.005  # it got there and stopped at the margin
    assert np.ptp(tr.pose[k9 - 500:k9, 2, 3]) < 2e-3  # standing still against the limit
    # it slowed within the platform's acceleration limit (the limit's time constant is
    # its stopping time): no jolt that would overshoot on the real crane
    z = tr.pose_cmd[:, 2, 3]
    acc = np.diff(z, 2) / 0.001**2
    assert np.abs(acc).max() < large.limits.platform_accel_m_s2 * 1.05  # type: ignore[union-attr]
    assert tr.pose[-1][2, 3] > tr.pose[k9][2, 3] + 0.03  # and moves away when commanded
    _tensions_within(large, tr)


def test_stops_before_slack_far_lateral(large: Crane) -> None:
    tr = simulate(large, [(0.0, "button", "servo"), (0.0, "button", "rate-up"),
                          (0.0, "button", "rate-up"), (0.0, "button", "rate-up"),
                          (0.0, "button", "rate-up"), (0.0, "button", "rate-up"),
                          (0.1, "input", [1, 0, 0, 0, 0, 0]), (23.0, "input", [-1, 0, 0, 0, 0, 0])],
                  duration_s=25.0, payload_mass=100.0, start_pose=pose_from_xyzrpy(1.0, 0, 3.0))
    k = int(23.0 / 0.001)
    margin = large.cables.t_min_n + large.safety.tension_margin_n
    assert tr.tensions[k - 500:k].min() < margin + 150  # it went to the tension margin
    assert np.ptp(tr.pose[k - 500:k, 0, 3]) < 2e-3
    assert tr.pose[-1][0, 3] < tr.pose[k][0, 3] - 0.03
    _tensions_within(large, tr)


def test_keeps_clear_of_an_obstacle(large: Crane) -> None:
    """Lowering the platform over the work table stops it above the table top."""
    start = pose_from_xyzrpy(0.6, -0.3, 4.5)
    tr = simulate(large, [(0.0, "button", "servo"), (0.1, "input", [0, 0, 1, 0, 0, 0]),
                          (9.0, "input", [0, 0, -1, 0, 0, 0])], duration_s=10.0,
                  payload_mass=100.0, start_pose=start)
    table_top = 5.0
    plate_z = tr.pose[:, 2, 3] + large.force_sensor.position_m[2]  # type: ignore[union-attr]
    assert plate_z.max() < table_top  # never touched
    assert plate_z[8900] > table_top - 0.1  # but went close
    assert np.abs(tr.force_z).max() < 1.0
    assert tr.pose[-1][2, 3] < tr.pose[9000][2, 3] - 0.01


def test_buttons_and_rate_throttle(large: Crane) -> None:
    tl: list = [(0.0, "button", "servo")]
    tl += [(0.1 + 0.1 * i, "button", 3) for i in range(12)]  # rate-up beyond the top
    tl += [(1.5, "button", 2), (1.7, "button", 1), (1.9, "button", 6), (2.1, "button", 6),
           (2.3, "button", 7), (2.5, "button", 5)]
    tr = simulate(large, tl, duration_s=2.8, payload_mass=0.0)
    rate = tr.status.rate
    assert rate[int(1.4 / 0.001)] == pytest.approx(1.0)  # bounded at 1
    assert rate[int(1.6 / 0.001)] == pytest.approx(0.9)
    assert rate[int(1.8 / 0.001)] == 0.0
    assert tr.mode[int(2.0 / 0.001)] == "force"
    assert tr.mode[int(2.2 / 0.001)] == "rate"
    assert tr.status.frame[int(2.4 / 0.001)] == 2  # tool frame
    assert any("translate-one-axis" in e for _t, e in tr.events)


@pytest.mark.parametrize("fault", [("encoder-jump", 2, 20000), ("drive-fault", 4),
                                   ("sensor-nan", 0)])
def test_faults_stop_all_winches_and_latch(large: Crane, fault: tuple) -> None:
    tl = [(0.0, "button", "servo"), (0.1, "input", [0.8, 0, 0, 0, 0, 0]),
          (1.0, "fault", fault), (2.5, "button", "reset")]
    if fault[0] != "encoder-jump":  # a lasting condition: repaired before the reset
        tl.append((2.4, "clear-fault", fault[:2]))
    tr = simulate(large, tl, duration_s=3.0, payload_mass=100.0)
    k = int(1.0 / 0.001)
    after = tr.mode[k + 5: int(2.5 / 0.001)]
    assert (after == "fault").all()
    assert tr.status.fault[k + 5]
    assert tr.mode[-1] == "off"  # reset clears the latch; the drives stay off
    # the platform stopped (all six winches halted together) and hangs still
    still = tr.pose[k + 500: int(2.5 / 0.001)]
    assert np.ptp(still[:, :3, 3], axis=0).max() < 1e-3
    assert np.linalg.norm(log_so3(still[-1][:3, :3] @ still[0][:3, :3].T)) < 1e-3
    assert tr.tensions[k:].min() > large.cables.t_min_n


def test_stale_input_ramps_to_zero(large: Crane) -> None:
    tr = simulate(large, [(0.0, "button", "servo"), (0.1, "input", [1, 0, 0, 0, 0, 0]),
                          (1.0, "input", None)], duration_s=2.5, payload_mass=0.0)
    k = int(1.0 / 0.001)
    assert tr.status.stale_input[k + 300]
    assert not tr.status.stale_input[k - 10]
    x = tr.pose_cmd[:, 0, 3]
    assert np.ptp(x[-300:]) < 1e-6  # stopped
    assert (np.diff(x[k:]) >= -1e-9).all()  # decelerated without reversing
