"""The live demo: ``robocrane demo --panel``.

The scripted teleoperation of :mod:`robocrane.apps.demo` (moves in the base, platform and
tool frames, a force-controlled touch-down, a lift-off, a stop) played in real time on
the simulated crane — the plant paced to the wall clock, the controller in the servo
host loop, the panel and ``robocrane ctl`` on its command channel. The first command
from the panel or ``ctl`` *takes over*: the script's remaining commands are dropped and
its joystick lets go (the input goes stale, as a joystick put down), and the operator
drives from the panel. After the script the run goes on until Ctrl-C (or
``duration_s``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robocrane.devices.interfaces import OperatorInput


def split_script(script: Sequence[tuple[float, str, Any]], press_s: float,
                 ) -> tuple[list[tuple[float, Any, list[int]]], list[tuple[float, str]]]:
    """A demo script's joystick part (operator steps ``(t, axes, buttons)``: the inputs
    and the numbered buttons, each pressed for ``press_s``) and its command part
    (``(t, command)``: named buttons and frames), each in time order."""
    joystick = [(t, kind, v) for t, kind, v in script
                if kind == "input" or (kind == "button" and isinstance(v, int))]
    marks = sorted({0.0} | {t for t, _k, _v in joystick}
                   | {t + press_s for t, kind, _v in joystick if kind == "button"})
    axes: Any = np.zeros(6)
    pressed: dict[int, float] = {}
    steps: list[tuple[float, Any, list[int]]] = []
    for m in marks:
        for t, kind, v in joystick:
            if t == m and kind == "input":
                axes = np.asarray(v, dtype=np.float64)
            elif t == m:
                pressed[int(v)] = t + press_s
        steps.append((m, axes, sorted(b for b, until in pressed.items() if until > m + 1e-12)))
    commands = [(float(t), str(v) if kind == "button" else f"frame:{v}")
                for t, kind, v in script
                if (kind == "button" and isinstance(v, str)) or kind == "frame"]
    return steps, sorted(commands, key=lambda c: c[0])


class TakeoverOperator:
    """The script's joystick until the operator takes over; then a joystick put down
    (idle, stale)."""

    def __init__(self, inner: Any, clock: Any) -> None:
        self.inner = inner
        self.clock = clock
        self.taken = False

    def read(self) -> OperatorInput:
        if self.taken:
            return OperatorInput.idle(self.clock.now(), stale=True)
        return self.inner.read()


class ScriptPlayer:
    """The host-loop hook that applies the script's commands at their times, until the
    operator takes over (:meth:`take_over`)."""

    def __init__(self, commands: list[tuple[float, str]], clock: Any,
                 operator: TakeoverOperator, duration_s: float = 0.0) -> None:
        self.commands = commands
        self.clock = clock
        self.operator = operator
        self.duration_s = duration_s
        self.next = 0
        self.taken_by = ""
        self.link: Any = None
        self._shown = ""
        self._last_show = -1.0

    @property
    def script_time_s(self) -> float:
        return float(self.clock.now() - self.clock.origin_s)

    def __call__(self, ctl: Any, st: Any) -> None:
        if not self.taken_by:
            t = self.script_time_s
            while self.next < len(self.commands) and self.commands[self.next][0] <= t:
                name = self.commands[self.next][1]
                self.next += 1
                ctl.command(name)  # (a recorded controller logs it, source "script")
        now = time.monotonic()
        if self.link is not None and now - self._last_show > 0.5:
            self._last_show = now
            text = self.state()
            if text != self._shown:
                self._shown = text
                self.link.snapshot.set_extra(script=text)

    def state(self) -> str:
        if self.taken_by:
            return f"taken over by {self.taken_by}"
        t = self.script_time_s
        if t < self.duration_s:
            return f"playing the demo script ({int(t)} of {self.duration_s:.0f} s)"
        return "the demo script has ended"

    def take_over(self, name: str, source: str, applied: bool) -> None:
        """The channel's ``on_command``: the first command from the panel or ``ctl`` ends
        the script."""
        if not self.taken_by:
            self.taken_by = source
            self.operator.taken = True
            print(f"robocrane demo: {source} took over ({name})", file=sys.stderr)


def realtime_controller(crane: Any, script: Sequence[tuple[float, str, Any]],
                        payload_kg: float, start_pose: Any = None) -> tuple[Any, ...]:
    """The controller on the simulated crane paced in real time, its joystick played from
    ``script`` (a demo script: inputs and numbered buttons; its commands are returned for
    a :class:`ScriptPlayer`): ``(ctl, plant, clock, scripted operator, takeover operator,
    commands, profile)``."""
    import dataclasses

    from robocrane.apps.simulate import BUTTON_PRESS_S, OPERATOR_PACKET_S
    from robocrane.control.controller import Controller, Devices
    from robocrane.control.settings import settings_from_profile
    from robocrane.control.solvers import DEFAULT_SOLVER
    from robocrane.devices.clock import PacedClock
    from robocrane.devices.scripted import ScriptedOperatorInput
    from robocrane.hwprofile import load_hw_profile
    from robocrane.sim.options import SimOptions
    from robocrane.sim.plant import SimulatedCrane

    profile = dataclasses.replace(load_hw_profile("sim"), clock="monotonic")
    settings = settings_from_profile(profile, crane)
    steps, commands = split_script(script, BUTTON_PRESS_S)
    sim = SimulatedCrane(crane, payload_mass=payload_kg, pose=start_pose,
                         options=SimOptions.from_profile(profile))
    clock = PacedClock(sim)
    scripted = ScriptedOperatorInput(steps, clock, origin_s=clock.origin_s,
                                     timeout_s=settings.operator_timeout_s,
                                     packet_period_s=OPERATOR_PACKET_S)
    operator = TakeoverOperator(scripted, clock)
    a = profile.analog
    devices = Devices(drives=sim.drives, operator=operator, clock=clock,
                      torque=sim.torque_output, analog=sim.analog,
                      force_channel=a.force_sensor_channel,
                      load_cell_channels=tuple(a.load_cell_channels),
                      load_cell_scale_v_per_n=a.load_cell_scale_v_per_n,
                      load_cell_offset_v=a.load_cell_offset_v)
    ctl = Controller(crane, devices, DEFAULT_SOLVER, settings, payload_kg)
    return ctl, sim, clock, scripted, operator, commands, profile


def restart_script_clock(clock: Any, plant: Any, scripted: Any) -> None:
    """Let the script's time start now (the set-up took a while)."""
    clock.origin_s = time.monotonic() - plant.time_s
    scripted.origin_s = clock.origin_s


def run_live_demo(model: str, *, port: int = 8080, host: str = "127.0.0.1",
                  allow_remote: bool = False, socket_path: str | Path | None = None,
                  record: str | Path | None = None, force: bool = False,
                  duration_s: float | None = None) -> int:
    """``robocrane demo --panel`` (see the module docstring); returns an exit status."""
    from robocrane import _io
    from robocrane.apps.channel import HostLink
    from robocrane.apps.demo import (
        TELEOP_DURATION_S,
        TELEOP_PAYLOAD_KG,
        TELEOP_SCRIPT,
        TELEOP_START,
    )
    from robocrane.apps.panel.process import PanelProcess
    from robocrane.apps.servo import run_servo
    from robocrane.control.solvers import DEFAULT_SOLVER
    from robocrane.model import load_crane
    from robocrane.poses import pose_from_xyzrpy

    crane = load_crane(model)
    start = pose_from_xyzrpy(*TELEOP_START) if crane.name == "nist-large" else None
    script = TELEOP_SCRIPT if crane.tools.get("pipe-flange") is not None else [
        e for e in TELEOP_SCRIPT if not (e[1] == "frame" and str(e[2]).startswith("tool"))]
    if record is not None:
        _io.claim(record, "overwrite" if force else "error")
    ctl, sim, clock, scripted, operator, commands, profile = realtime_controller(
        crane, script, TELEOP_PAYLOAD_KG, start)
    settings = ctl.settings
    rec = None
    run_ctl: Any = ctl
    if record is not None:
        from robocrane.apps.log.meta import session_metadata
        from robocrane.apps.log.recorder import RecordedController, SessionRecorder

        meta = session_metadata(kind="demo", crane=crane, profile=profile, settings=settings,
                                payload_mass=TELEOP_PAYLOAD_KG, payload_com=(0.0, 0.0, 0.0),
                                solver=DEFAULT_SOLVER, start_pose=start, timeline=script)
        rec = SessionRecorder(record, ctl, kind="demo", metadata=meta, plant=sim, force=force)
        run_ctl = RecordedController(ctl, rec, source="script")
    player = ScriptPlayer(commands, clock, operator, TELEOP_DURATION_S)
    link = panel = None
    try:
        link = HostLink(run_ctl, socket_path=socket_path, recorder=rec, raw_ctl=ctl,
                        on_command=player.take_over, info={"demo": True})
        player.link = link
        panel = PanelProcess(link.socket_path or "", host, port, allow_remote)
        print(f"robocrane demo: the teleoperation demo plays in real time; the first command "
              f"from the panel or `robocrane ctl --socket {link.socket_path}` takes over; "
              "Ctrl-C ends", file=sys.stderr)
        restart_script_clock(clock, sim, scripted)
        return run_servo(run_ctl, profile, duration_s=duration_s, servo_on=False,
                         print_every_s=5.0, hooks=[player, link])
    finally:
        if panel is not None:
            panel.close()
        if link is not None:
            link.close()
        if rec is not None:
            r = rec.close()
            print(f"robocrane demo: session log {r.path}: {r.cycles} cycles", file=sys.stderr)


__all__ = ["ScriptPlayer", "TakeoverOperator", "realtime_controller", "restart_script_clock",
           "run_live_demo", "split_script"]
