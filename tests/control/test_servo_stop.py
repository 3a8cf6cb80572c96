"""The servo command's end (``robocrane servo``, Ctrl-C or ``--duration``): the drives are
brought to rest together and always left disabled — also when the halt never confirms
or a latched fault ignores the stop."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from robocrane.apps.servo import open_controller, stop_servo
from robocrane.control.controller import STOP_TIMEOUT_S
from robocrane.control.solvers import DEFAULT_SOLVER
from robocrane.devices.interfaces import DriveMode


def _moving_controller():  # type: ignore[no-untyped-def]
    _crane, _profile, ctl = open_controller("nist-large", "sim", 0.0, DEFAULT_SOLVER)
    ctl.start()
    ctl.command("servo")
    ctl.auto_twist = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.05])
    clock = ctl.devices.clock
    t = clock.now()
    for _ in range(600):
        ctl.step()
        t += ctl.dt
        clock.sleep_until(t)
    assert np.abs(ctl.lspeed_meas).max() > 1e-3  # the cables are running
    return ctl, t


def _all_off(ctl) -> bool:  # type: ignore[no-untyped-def]
    return bool(np.all(ctl.devices.drives.status().mode == int(DriveMode.OFF)))


def test_stop_halts_then_disables() -> None:
    ctl, t = _moving_controller()
    clock = ctl.devices.clock
    t0 = clock.now()
    stop_servo(ctl, t)
    assert _all_off(ctl) and not ctl.disable_pending
    assert clock.now() - t0 < STOP_TIMEOUT_S  # the halt confirmed: no waiting for the timeout
    assert np.abs(ctl.lspeed_meas).max() < 1e-3  # at rest when the torque went off


def test_stop_disables_when_the_halt_never_confirms() -> None:
    ctl, t = _moving_controller()
    drives = ctl.devices.drives
    status = drives.status

    def unconfirmed(out=None):  # type: ignore[no-untyped-def]
        st = status(out)
        st.trajectory_complete[:] = False  # a drive that never reports "target reached"
        return st

    drives.status = unconfirmed
    clock = ctl.devices.clock
    t0 = clock.now()
    stop_servo(ctl, t)
    drives.status = status
    assert _all_off(ctl)
    # the platform came to rest under control, then the halt waited for the controller's
    # timeout (not a fixed count of cycles that can end just before it), not much longer
    at_rest = next(t for t, e in ctl.mode.events if e == "at rest -> stopped")
    assert at_rest - t0 < 1.0
    assert STOP_TIMEOUT_S <= clock.now() - at_rest <= STOP_TIMEOUT_S + 0.1


def test_stop_after_a_fault_waits_for_rest_then_disables() -> None:
    ctl, t = _moving_controller()
    ctl._fault("injected for the test")  # latched: the stop command is ignored
    assert not ctl.command("stop")
    stop_servo(ctl, t)
    assert _all_off(ctl)
    assert np.abs(ctl.lspeed_meas).max() < 1e-3
