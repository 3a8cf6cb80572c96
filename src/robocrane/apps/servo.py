"""Drop-in servo mode: the controller on the devices a hardware profile names, in a
host loop paced by the devices' clock (``robocrane servo``).

:func:`open_controller` builds the model, the devices and the controller from a
profile; :func:`run_servo` runs the loop until a duration ends or Ctrl-C, printing a
status line now and then; :func:`stop_servo` is its end in every case: the stop
command, the six drives brought to rest together, then disabled.
"""

from __future__ import annotations

import gc
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

CycleHook = Callable[[Any, Any], None]
"""Called as ``hook(ctl, status)`` once per cycle, right after the step and before the
loop sleeps (the command channel: it drains commands and publishes a snapshot); it must
not raise and must return quickly."""


def freeze_heap() -> None:
    """Collect once, then exempt everything allocated so far from the collector.

    Start-up leaves a large heap (numba, MuJoCo, canopen, numpy objects); a
    full collection traverses all of it and stalls every thread for 60-150 ms
    on the project's machine, longer than a drive's heartbeat timeout. Frozen,
    those objects are never traversed again: collections only see what the
    loop itself allocates, which is little. Call it once the devices are open
    and the controller has started, before the real-time loop.
    """
    gc.collect()
    gc.freeze()


def open_controller(model: str, hw: str, payload_kg: float, solver: str) -> tuple[Any, Any, Any]:
    """``(crane, profile, controller)`` for a model, a hardware profile (name or path), the
    payload the controller is told of, and a solver profile."""
    from robocrane.control.controller import Controller
    from robocrane.control.settings import settings_from_profile
    from robocrane.devices.open import open_devices
    from robocrane.hwprofile import load_hw_profile
    from robocrane.model import load_crane

    crane = load_crane(model)
    profile = load_hw_profile(hw)
    devices = open_devices(profile, crane, payload_mass=payload_kg)
    settings = settings_from_profile(profile, crane)
    ctl = Controller(crane, devices, solver, settings, payload_kg)
    return crane, profile, ctl


def run_servo(ctl: Any, profile: Any, *, duration_s: float | None = None, servo_on: bool = False,
              print_every_s: float = 1.0, json_lines: bool = False,
              hooks: Sequence[CycleHook] = ()) -> int:
    """The host loop: one :meth:`~robocrane.control.Controller.step` per period on the
    devices' clock until ``duration_s`` (None: until Ctrl-C), then :func:`stop_servo`;
    each of ``hooks`` is called after every step (:data:`CycleHook`)."""
    clock = ctl.devices.clock
    ctl.start()
    freeze_heap()
    if servo_on:
        ctl.command("servo")
    dt = ctl.dt
    t_next = clock.now()
    t_end = None if duration_s is None else t_next + duration_s
    last_print = -1.0
    print(f"robocrane servo: {profile.name} ({profile.source}), period {dt * 1000:.1f} ms; "
          "Ctrl-C stops (zero commands, drives disabled)", file=sys.stderr)
    try:
        while t_end is None or t_next < t_end:
            st = ctl.step()
            for hook in hooks:
                hook(ctl, st)
            now = clock.now()
            if now - last_print >= print_every_s:
                last_print = now
                xyz = ctl.pose_est[:3, 3]
                if json_lines:
                    row = {k: v for k, v in st.as_dict().items() if k != "timings_us"}
                    row["position_m"] = [round(float(v), 5) for v in xyz]
                    print(json.dumps(row), flush=True)
                else:
                    print(f"{now:9.2f} s  {st.mode.name.lower():9s} rate {st.rate:.1f}  at "
                          f"({xyz[0]:+.3f}, {xyz[1]:+.3f}, {xyz[2]:+.3f}) m  margin "
                          f"{st.min_margin_n:8.0f} N{'  STALE' if st.stale_input else ''}  "
                          f"{st.fault}", flush=True)
            t_next += dt
            clock.sleep_until(t_next)
    except KeyboardInterrupt:
        pass
    finally:
        stop_servo(ctl, t_next)
    return 0


def stop_servo(ctl: Any, t_next: float) -> None:
    """The servo command's end: the stop command, then cycles until the controller has
    brought the six drives to rest together and disabled them (it does so at
    ``STOP_TIMEOUT_S`` at the latest; after a latched fault, which ignores the stop,
    until the fault's halt has brought them to rest), then the drives disabled once
    more whatever happened, so that the command never leaves a drive enabled — and
    never removes torque from a drum still turning before the timeout. ``t_next``: the
    next cycle's start on the devices' clock."""
    from robocrane.control.controller import STOP_TIMEOUT_S

    clock = ctl.devices.clock
    dt = ctl.dt
    ctl.command("stop")
    deadline = clock.now() + STOP_TIMEOUT_S + 0.5
    try:
        ctl.step()  # (a fresh drive status)
        while (ctl.disable_pending or not ctl.drives_at_rest) and clock.now() < deadline:
            ctl.step()
            t_next += dt
            clock.sleep_until(t_next)
    finally:
        ctl.devices.drives.disable()
