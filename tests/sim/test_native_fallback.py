"""The plant's two stepping paths: MuJoCo called by address from compiled code
(:func:`robocrane.sim.kernel.run_native`) and the public-API fallback (a Python loop
over ``mujoco.mj_step1``/``mj_step2`` around the same compiled substep).

Both run here, in the default suite, so the fallback cannot rot while the native path
works: they do the same arithmetic in the same order, so they must agree bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

import robocrane
from robocrane._cabi import NATIVE_ENV, mujoco_steppers, native_requested
from robocrane.crane import Crane
from robocrane.errors import RobocraneError

pytest.importorskip("mujoco")
from robocrane.sim import SimOptions, SimulatedCrane


def test_native_stepping_is_available_here() -> None:
    """CI must run both paths: here MuJoCo's entry points and structs are reachable."""
    assert mujoco_steppers() is not None


def test_native_and_python_loops_agree(large: Crane) -> None:
    """The compiled batch loop and the Python fallback give the same trajectory
    (same compiled substep, same MuJoCo calls: bitwise equal)."""
    sims = [SimulatedCrane(large, options=SimOptions(native=flag)) for flag in (True, False)]
    assert sims[0].native and not sims[1].native
    for sim in sims:
        sim.apply_external_wrench([0.0, 100.0, 0.0, 0.0, 0.0, 20.0])
        sim.step(900)
    np.testing.assert_array_equal(sims[0].pose(), sims[1].pose())
    np.testing.assert_array_equal(sims[0].state, sims[1].state)
    np.testing.assert_array_equal(sims[0].istate, sims[1].istate)


def test_the_environment_forces_the_fallback(large: Crane,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(NATIVE_ENV, "0")
    assert native_requested() is False and not SimulatedCrane(large).native
    assert SimulatedCrane(large, options=SimOptions(native=True)).native  # the option wins
    monkeypatch.setenv(NATIVE_ENV, "1")
    assert native_requested() is True and SimulatedCrane(large).native
    monkeypatch.setenv(NATIVE_ENV, "")
    assert native_requested() is None and SimulatedCrane(large).native
    assert native_requested({NATIVE_ENV: "off"}) is False


def test_insisting_on_native_stepping_where_it_cannot_work_fails(
        large: Crane, monkeypatch: pytest.MonkeyPatch) -> None:
    from robocrane.sim import plant

    monkeypatch.setattr(plant, "mujoco_steppers", lambda: None)  # a MuJoCo without them
    assert not SimulatedCrane(large).native
    with pytest.raises(RobocraneError, match="native stepping is not available"):
        SimulatedCrane(large, options=SimOptions(native=True))


def test_the_closed_loop_is_the_same_on_the_fallback(large: Crane,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The controller on the plant, through the boards' handlers and the drives, with
    the plant stepping either way: the same trace, bit for bit."""
    timeline = [(0.0, "button", "servo"), (0.05, "input", [0.5, 0.0, 0.3, 0.0, 0.0, 0.2]),
                (0.25, "input", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0])]
    traces = []
    for env in ("1", "0"):
        monkeypatch.setenv(NATIVE_ENV, env)
        assert SimulatedCrane(large).native is (env == "1")  # as simulate() builds it
        traces.append(robocrane.simulate(large, timeline, duration_s=0.4, payload_mass=100.0,
                                         seed=0))
    a, b = traces
    assert float(np.abs(a.pose[-1][:3, 3] - a.pose[0][:3, 3]).max()) > 3e-4  # it moved
    for name in ("pose", "pose_estimate", "lengths_cmd", "lengths_meas", "tensions", "force_z"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
