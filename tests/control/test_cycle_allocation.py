"""The control cycle stays lean: no growth of retained memory, little transient allocation.

``Controller.step`` works on buffers allocated at construction; what it still
allocates per cycle is a handful of small Python objects (floats, a tuple or
two). A regression that allocates arrays in the hot path (a 6×6 matrix is
already ~400 bytes) or keeps objects per cycle shows up here. Measured with
``tracemalloc`` while the platform moves in rate mode on the simulated crane.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from robocrane.apps.simulate import simulate
from robocrane.control.controller import Controller
from robocrane.poses import pose_from_xyzrpy

TRANSIENT_BUDGET_B = 1536
"""Peak transient allocation allowed in one cycle [bytes] (measured: ~0.9 KiB; two
extra 6×6 arrays in the cycle exceed it)."""


@pytest.mark.parametrize("near_obstacle", [False, True])
def test_cycle_allocates_little_and_retains_nothing(near_obstacle: bool) -> None:
    """In open space, and just above the work table, where the close pairs' distances
    are predicted from their gradients between exact evaluations spread over the
    cycles."""
    held: dict[str, Controller] = {}
    axes = [0.3, -0.2, 0.0, 0.0, 0.0, 0.2] if near_obstacle else [0.6, 0.2, 0.0, 0.0, 0.0, 0.3]
    script = [(0.0, "button", "servo"), (0.05, "input", axes)]
    start = pose_from_xyzrpy(0.6, -0.3, 4.79) if near_obstacle else None  # 6 cm above the table
    simulate("nist-large", script, duration_s=0.3, payload_mass=200.0, start_pose=start,
             on_controller=lambda c: held.setdefault("ctl", c))
    ctl = held["ctl"]
    clock = ctl.devices.clock

    def cycle() -> None:
        ctl.step()
        clock.sleep_until(clock.now() + ctl.dt)

    for _ in range(300):  # warm: compiled kernels, caches
        cycle()
    moving_from = ctl.pose_est[:3, 3].copy()
    tracemalloc.start()
    try:
        peaks = np.empty(1000)
        base, _ = tracemalloc.get_traced_memory()
        for i in range(peaks.size):
            tracemalloc.reset_peak()
            now, _ = tracemalloc.get_traced_memory()
            ctl.step()
            peaks[i] = tracemalloc.get_traced_memory()[1] - now
            clock.sleep_until(clock.now() + ctl.dt)
        retained = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    assert not ctl.status.fault and ctl.status.qp_ok
    assert np.linalg.norm(ctl.pose_est[:3, 3] - moving_from) > 0.01  # it was moving
    assert (ctl.n_clear > 0) == near_obstacle
    # the peak includes the simulated devices' reads and writes (physics runs in
    # sleep_until, outside the measurement)
    assert np.median(peaks) < TRANSIENT_BUDGET_B, np.median(peaks)
    assert retained < 16 * 1024, retained  # 1000 cycles keep nothing


RARE_PATHS = """
from robocrane.control.core.check import check_step
from robocrane.control.core.statics import tension_state
from robocrane.control.torque import compensation_torques
from robocrane.control.settings import ControllerSettings
from robocrane.apps.simulate import simulate
fns = [tension_state, check_step, compensation_torques]
loaded = []
hook = lambda ctl: loaded.append([len(f.signatures) for f in fns])
stiff = [(0.0, "button", "servo"), (0.05, "button", "stiffness"),
         (0.1, "input", [0.3, 0.0, 0.0, 0.0, 0.0, 0.0])]
tr = simulate("nist-large", stiff, duration_s=0.3, payload_mass=100.0, on_controller=hook)
assert "stiffness" in tr.mode, set(tr.mode)
torque = [(0.0, "button", "servo"), (0.05, "input", [0.3, 0.0, 0.0, 0.0, 0.0, 0.0])]
simulate("nist-large", torque, duration_s=0.2, payload_mass=100.0,
         settings=ControllerSettings(output="torque"), on_controller=hook)
after = [len(f.signatures) for f in fns]
assert min(loaded[0]) >= 1 and loaded[0] == after, (loaded, after)
"""


def test_the_rarer_paths_kernels_are_loaded_before_the_loop() -> None:
    """In a fresh process, the controller loads the kernels of the stiffness mode and the
    torque output when it is built: entering those modes compiles or loads nothing."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    src = str(Path(__file__).resolve().parents[2] / "src")
    env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
    done = subprocess.run([sys.executable, "-c", RARE_PATHS], env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
