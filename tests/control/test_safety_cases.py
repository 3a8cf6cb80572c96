"""The cases of issue 13, each as a regression test, asserted on the simulated crane's
ground truth (its true tensions and pose), not on the controller's own status."""

from __future__ import annotations

import numpy as np
import pytest

import robocrane
from robocrane.apps.simulate import simulate
from robocrane.crane import Crane
from robocrane.devices.interfaces import DriveMode
from robocrane.errors import RobocraneError
from robocrane.poses import pose_from_xyzrpy

from ..conftest import MODELS

pytestmark = pytest.mark.slow

DT = 0.001


@pytest.fixture(scope="module")
def large() -> Crane:
    return robocrane.load_crane(MODELS / "nist-large.toml")


def _first_fault(tr) -> int | None:  # type: ignore[no-untyped-def]
    idx = [i for i, f in enumerate(tr.status.fault) if f]
    return idx[0] if idx else None


def test_1_full_upward_input_at_800_kg_keeps_every_true_tension(large: Crane) -> None:
    """Three rate-ups, then full upward input for 20 s at 800 kg from (0, 0, 1.5): the
    platform stops at the tension constraint near the upper plane without a true
    tension above t_max, without a fault, and without a sustained oscillation."""
    tl = [(0.0, "button", "servo"), (0.0, "button", 3), (0.1, "button", 3), (0.2, "button", 3),
          (0.3, "input", [0, 0, -1, 0, 0, 0])]
    tr = simulate(large, tl, duration_s=20.3, payload_mass=800.0,
                  start_pose=pose_from_xyzrpy(0, 0, 1.5, 0, 0, 0))
    assert _first_fault(tr) is None, sorted(set(tr.status.fault))
    assert tr.tensions.max() <= large.cables.t_max_n
    assert tr.tensions.min() >= large.cables.t_min_n
    late = tr.t > 16.0
    assert np.ptp(tr.pose[late, 2, 3]) < 2e-3  # standing, not swinging
    assert tr.pose[-1, 2, 3] < 0.8  # it did go up to the constraint


def test_2_a_broken_cable_is_noticed_and_all_six_stop(large: Crane) -> None:
    tr = simulate("nist-large", [(0, "button", "servo"), (1.0, "fault", ["cable-slack", 1])],
                  duration_s=4, payload_mass=200)
    k = _first_fault(tr)
    assert k is not None and "cable 2 slack or broken" in tr.status.fault[k]
    assert tr.t[k] - 1.0 <= 0.1  # within 100 ms
    assert (tr.mode[k:] == "fault").all()
    assert tr.tensions[k:].max() <= large.cables.t_max_n  # the other five not overloaded


def _drive_modes_at_end(timeline, **kw):  # type: ignore[no-untyped-def]
    modes: list = []

    def hook(ctl) -> None:  # type: ignore[no-untyped-def]
        step = ctl.step

        def stepping():  # type: ignore[no-untyped-def]
            st = step()
            modes[:] = [ctl.drive_status.mode.copy()]
            return st

        ctl.step = stepping

    tr = simulate("nist-large", timeline, on_controller=hook, **kw)
    return tr, modes[0]


def test_3_a_stuck_encoder_is_noticed_before_the_platform_runs_away(large: Crane) -> None:
    tl = [(0, "button", "servo"), (0.1, "input", [0.8, 0, 0.3, 0, 0, 0.5]),
          (0.6, "fault", ["encoder-stuck", 2])]
    tr, drive_modes = _drive_modes_at_end(tl, duration_s=3.0, payload_mass=200.0)
    k = _first_fault(tr)
    assert k is not None and "encoder is not counting" in tr.status.fault[k]
    assert tr.t[k] - 0.6 <= 0.1
    travel = np.linalg.norm(tr.pose[k:, :3, 3] - tr.pose[k, :3, 3], axis=1).max()
    assert travel < 0.01
    assert tr.tensions[k:].max() <= large.cables.t_max_n
    assert tr.tensions[k:].min() >= large.cables.t_min_n
    assert np.all(drive_modes == int(DriveMode.OFF))  # braked: a blind loop cannot halt


def test_4_what_is_driven_is_what_was_verified(large: Crane) -> None:
    """A mixed run: the set-points are the commanded pose's cable lengths every cycle, a
    +X move starts without going backwards, and after the input goes to zero the
    platform stops within the commanded motion's braking distance plus one cycle."""
    tl = [(0, "button", "servo"), (0.0, "button", 3), (0.1, "button", 3),
          (0.2, "input", [1, 0, 0, 0, 0, 0]), (1.5, "input", [0, 0.6, 0.3, 0, 0, 0.4]),
          (3.0, "frame", "platform"), (3.0, "input", [0.3, -0.5, 0, 0.4, 0.2, 0]),
          (5.0, "input", [0, 0, 0, 0, 0, 0])]
    stops: list[float] = []

    def hook(ctl) -> None:  # type: ignore[no-untyped-def]
        step = ctl.step

        def stepping():  # type: ignore[no-untyped-def]
            if ctl.number == int(5.0 / DT):  # the cycle the input goes to zero
                stops.append(ctl.cycle.profile.stopping_distance())
                stops.append(float(np.linalg.norm(ctl.cycle.xi[:3])))
            return step()

        ctl.step = stepping

    tr = simulate(large, tl, duration_s=7.0, payload_mass=200.0, on_controller=hook)
    assert _first_fault(tr) is None
    moving = tr.mode != "off"
    err = np.abs(tr.lengths_cmd[moving] - large.cable_lengths(tr.pose_cmd[moving]))
    assert err.max() <= 0.5e-3
    k0, k1 = int(0.2 / DT), int(0.35 / DT)
    assert (tr.pose[k0:k1, 0, 3] - tr.pose[k0, 0, 3]).min() > -1e-5  # no backwards start
    k5 = int(5.0 / DT)
    braking, speed = stops
    travel = np.linalg.norm(tr.pose_cmd[-1, :3, 3] - tr.pose_cmd[k5, :3, 3])
    assert travel <= braking + speed * DT + 1e-4
    assert np.linalg.norm(tr.pose[-1, :3, 3] - tr.pose_cmd[-1, :3, 3]) < 1e-3  # it got there
    assert np.ptp(tr.pose[-300:, :3, 3], axis=0).max() < 1e-4  # and stands


@pytest.mark.parametrize("name", ["nist-large", "nist-mobile"])
@pytest.mark.parametrize("leave", ["stiffness", "force", "home", "stop"])
def test_5_leaving_stiffness_keeps_every_cable_taut(name: str, leave: str) -> None:
    """Displaced by a wrench and moving in stiffness mode, then switched to rate, force,
    home or stop: every true tension stays at or above t_min through the switch."""
    crane = robocrane.load_crane(MODELS / f"{name}.toml")
    big = name == "nist-large"
    wrench = [400.0, -200.0, 0, 0, 0, 60.0] if big else [40.0, -20.0, 0, 0, 0, 6.0]
    tl = [(0, "button", "servo"), (0.1, "button", "stiffness"),
          (0.2, "input", [0.6, 0.3, 0, 0, 0, 0.3]), (0.5, "wrench", wrench),
          (1.0, "button", leave)]
    tr = simulate(crane, tl, duration_s=2.5, payload_mass=0.8 * crane.payload.max_mass_kg)
    assert _first_fault(tr) is None, sorted(set(tr.status.fault))
    assert tr.tensions[int(0.9 / DT):].min() >= crane.cables.t_min_n


def test_6_the_reproducer_of_a_spurious_profile_fault_runs_clean() -> None:
    tl = [(0, "button", "servo"), (0.01, "button", 3), (0.02, "button", 3),
          (0.03, "button", "reset"), (0.04, "button", 2),
          (0.32, "input", [-0.65, 0.92, 0.71, 0, 0.86, 0]), (0.57, "button", "rate-up")]
    tr = simulate("nist-large", tl, duration_s=1.5, payload_mass=751.3,
                  start_pose=pose_from_xyzrpy(-0.377, -0.138, 2.601, 0.072, -0.115, 0.033))
    assert _first_fault(tr) is None, sorted(set(tr.status.fault))


def test_7_a_payload_above_the_rating_is_refused(large: Crane) -> None:
    with pytest.raises(RobocraneError, match="above the rating"):
        simulate(large, [], duration_s=0.01, payload_mass=1e6)
    from robocrane.apps.cli import main

    assert main(["servo", "--payload", "1000000", "--servo-on", "--duration", "0.1"]) == 2


def test_7_a_payload_the_controller_was_not_told_of_is_noticed(large: Crane) -> None:
    """Told 0 kg while the crane carries 700: the load cells say otherwise at servo-on."""
    tr = simulate(large, [(0.0, "button", "servo")], duration_s=0.5, payload_mass=0.0,
                  sim_payload_mass=700.0)
    k = _first_fault(tr)
    assert k is not None and "payload disagrees" in tr.status.fault[k]
    assert tr.t[k] < 0.1


def test_7_an_estimate_that_fails_latches_the_stale_estimate_fault(large: Crane) -> None:
    """A drifting encoder (the simulated fault that leaves no pose with the measured
    lengths) while the drives are off: the estimate's forward kinematics fails and the
    controller latches it."""
    tr = simulate(large, [(0.1, "fault", ["encoder-drift", 0, 200])], duration_s=0.6,
                  payload_mass=100.0)
    k = _first_fault(tr)
    assert k is not None and "forward kinematics failed" in tr.status.fault[k]
    assert (tr.mode[k:] == "fault").all()
    tr = simulate(large, [(0.0, "button", "servo"), (0.1, "fault", ["encoder-drift", 0, 200]),
                          (0.6, "clear-fault", ["encoder-drift", 0])], duration_s=0.8,
                  payload_mass=100.0)
    assert _first_fault(tr) is not None  # under control the supervision stops it too


class _LateBus:
    """The simulated drives behind a bus that delivers a new position sample only every
    ``every``-th cycle (the others repeat the last one, their sample counter unchanged):
    what a loaded host's CAN receive thread does."""

    def __init__(self, drives, every: int) -> None:  # type: ignore[no-untyped-def]
        self._d, self._every, self._k = drives, every, 0
        self._last = np.zeros(6, dtype=np.int64)
        self._seq = 0

    def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
        return getattr(self._d, name)

    def read_counts(self, out):  # type: ignore[no-untyped-def]
        if self._k % self._every == 0:
            self._d.read_counts(self._last)
            self._seq += 1
        self._k += 1
        out[:] = self._last
        return out

    def status(self, out=None):  # type: ignore[no-untyped-def]
        st = self._d.status(out)
        st.feedback_seq[:] = self._seq
        return st


@pytest.fixture(scope="module")
def no_cells(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """hw/sim.toml without load cells (the stuck-encoder check then counts alone)."""
    from ..conftest import ROOT

    text = (ROOT / "hw" / "sim.toml").read_text()
    text = text.replace("load_cell_channels = [1, 2, 3, 4, 5, 6]", "load_cell_channels = []")
    path = tmp_path_factory.mktemp("hw") / "sim-no-cells.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("stuck", [False, True])
def test_late_position_samples_are_no_stuck_encoder_and_a_stuck_one_still_is(
        large: Crane, no_cells, stuck: bool) -> None:  # type: ignore[no-untyped-def]
    """Without load cells, at full speed, with a new position sample only every 16 ms
    (a loaded host's bus), the set-point runs ~50 counts ahead of a still count between
    two samples: that is no stuck encoder (it was, at 0.48 s). A stuck encoder behind the
    same bus is still caught, one sample period later than with a sample every cycle."""
    def hook(ctl) -> None:  # type: ignore[no-untyped-def]
        ctl.devices.drives = _LateBus(ctl.devices.drives, 16)

    tl = [(0, "button", "servo"), (0, "button", "rate:1.0"),
          (0.1, "input", [1.0, 0, 0.3, 0, 0, 0.5])]
    if stuck:
        tl.append((0.6, "fault", ["encoder-stuck", 0]))
    tr = simulate(large, tl, duration_s=1.5, payload_mass=200.0, on_controller=hook,
                  hw=no_cells)
    k = _first_fault(tr)
    if not stuck:
        assert k is None, tr.status.fault[k]
        assert np.linalg.norm(tr.pose[-1, :3, 3] - tr.pose[0, :3, 3]) > 0.05  # it moved
    else:
        assert k is not None and "cable 1's encoder is not counting" in tr.status.fault[k]
        assert tr.t[k] - 0.6 <= 0.011 + 0.016  # (0.011 s with a sample every cycle)
        assert tr.tensions[k:].max() <= large.cables.t_max_n
