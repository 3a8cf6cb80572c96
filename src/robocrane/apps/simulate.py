"""``robocrane.simulate``: the controller on the simulated crane from a scripted timeline.

This is the scripting API of the regression tests::

    trace = robocrane.simulate("models/nist-large.toml", [
        (0.0, "button", "servo"),              # a command name, or a joystick button 1..9
        (0.5, "frame", "platform"),            # base | platform | tool:NAME | base-aligned:NAME
        (0.5, "input", [0.2, 0, 0, 0, 0, 0]),  # normalised operator vector, held until the next
        (3.0, "input", [0, 0, 0, 0, 0, 0]),
    ], duration_s=5.0, payload_mass=100.0, seed=0)

Timeline events ``(t_s, kind, value)``, applied at the first cycle at or after ``t_s``:

* ``button``: a command name (:mod:`robocrane.control.modes`), applied as from
  the front panel; or a joystick button number, pressed on the scripted
  operator device for :data:`BUTTON_PRESS_S` (so the button map applies);
* ``frame``: the command frame (``base``, ``platform``, ``tool:NAME``,
  ``base-aligned:NAME``; ``tool`` alone uses the model's first tool);
* ``input``: the operator's normalised 6-vector (three translations, then three
  rotations, in the command frame), held until the next ``input``;
  ``None`` is a dropout (the device stops sending; the input goes stale);
* ``wrench``: an external wrench ``(f, m)`` on the simulated platform (about its
  origin, base frame) from then on — the controller is not told;
* ``fault``: ``(kind, index)`` or ``(kind, index, counts)`` injected into the
  simulated crane (:mod:`robocrane.sim.faults`); ``clear-fault`` removes one.

Every cycle is recorded in the returned :class:`Trace`; with ``record=FILE.mcap``
also in a session log (:mod:`robocrane.apps.log`), with the commands the timeline
applied and what it did to the simulated crane.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane.control.controller import STAGES, Controller, Devices, StepStatus
from robocrane.control.modes import Mode, valid_command
from robocrane.control.settings import ControllerSettings, settings_from_profile
from robocrane.control.solvers import DEFAULT_SOLVER
from robocrane.crane import Crane
from robocrane.errors import RobocraneError

FloatArray = NDArray[np.float64]

BUTTON_PRESS_S = 0.05
"""How long a scripted joystick button stays pressed [s]."""

OPERATOR_PACKET_S = 0.01
"""The scripted operator device reports like a joystick streaming at 100 Hz [s]."""

EVENT_KINDS = ("button", "frame", "input", "wrench", "fault", "clear-fault")


class TimelineError(RobocraneError):
    """A timeline event the simulator refuses.

    Attributes:
        index: the event's position in the timeline as given (0-based).
        problem: what is wrong with it.
    """

    def __init__(self, index: int, problem: str) -> None:
        self.index = index
        self.problem = problem
        super().__init__(f"timeline[{index}]: {problem}")


@dataclass
class StatusTrace:
    """Per-cycle controller status as arrays; ``trace.status[i]`` gives one cycle as a dict."""

    step_fraction: FloatArray
    min_margin_n: FloatArray
    limiting_cable: NDArray[np.int64]
    active: NDArray[np.int64]
    qp_ok: NDArray[np.bool_]
    stale_input: NDArray[np.bool_]
    fk_iterations: NDArray[np.int64]
    timings_s: FloatArray
    fault: list[str]
    frame: NDArray[np.int64]
    rate: FloatArray

    def __len__(self) -> int:
        return len(self.step_fraction)

    def __getitem__(self, i: int) -> dict[str, Any]:
        st = StepStatus(
            t_s=0.0, frame=int(self.frame[i]), rate=float(self.rate[i]),
            active=int(self.active[i]), min_margin_n=float(self.min_margin_n[i]),
            limiting_cable=int(self.limiting_cable[i]), step_fraction=float(self.step_fraction[i]),
            qp_ok=bool(self.qp_ok[i]), fk_iterations=int(self.fk_iterations[i]),
            stale_input=bool(self.stale_input[i]), fault=self.fault[i],
            timings_s=self.timings_s[i],
        )
        d = st.as_dict()
        del d["t_s"], d["mode"], d["force_z_n"], d["fk_residual_m"]
        return d


@dataclass
class Trace:
    """One row per control cycle (see the module docstring for what each holds).

    Attributes:
        t: ``(N,)`` cycle start times [s].
        pose: ``(N, 4, 4)`` platform pose of the simulated crane (ground truth).
        pose_estimate: ``(N, 4, 4)`` the controller's estimate (FK of the encoders).
        pose_cmd: ``(N, 4, 4)`` the verified commanded pose.
        lengths_cmd: ``(N, 6)`` cable-length set-points sent to the drives [m].
        lengths_meas: ``(N, 6)`` lengths from the encoders [m].
        tensions: ``(N, 6)`` cable tensions in the simulated crane (ground truth) [N].
        force_z: ``(N,)`` force-sensor reading [N].
        mode: ``(N,)`` mode names per cycle.
        status: per-cycle status (:class:`StatusTrace`).
        events: mode changes and faults ``(t_s, text)``.
    """

    t: FloatArray
    pose: FloatArray
    pose_estimate: FloatArray
    pose_cmd: FloatArray
    lengths_cmd: FloatArray
    lengths_meas: FloatArray
    tensions: FloatArray
    force_z: FloatArray
    mode: NDArray[np.str_]
    status: StatusTrace
    events: list[tuple[float, str]] = field(default_factory=list)
    crane: Crane | None = None
    log: dict[str, Any] | None = None
    """The session log's report when the run was recorded (path, cycles, drops)."""

    def summary(self) -> dict[str, Any]:
        """Headline figures of a run."""
        tt = self.status.timings_s[:, -1]
        moving = self.mode != "off"
        return {
            "duration_s": float(self.t[-1] - self.t[0]) if len(self.t) else 0.0,
            "cycles": len(self.t),
            "min_tension_n": float(self.tensions.min()),
            "max_tension_n": float(self.tensions.max()),
            "min_margin_n": float(self.status.min_margin_n[moving].min()) if moving.any() else 0.0,
            "max_estimate_error_m": float(np.abs(self.pose_estimate[:, :3, 3]
                                                 - self.pose[:, :3, 3]).max()),
            "cycle_median_us": float(np.median(tt) * 1e6),
            "cycle_p99_us": float(np.percentile(tt, 99) * 1e6),
            "faults": sorted({f for f in self.status.fault if f}),
        }


def _parse_timeline(timeline: Iterable[Sequence[Any]], tools: Sequence[str],
                    duration_s: float) -> list[tuple[float, str, Any]]:
    events = []
    for k, ev in enumerate(timeline):
        events.append(_parse_event(k, ev, tools))
    events.sort(key=lambda e: e[0])
    del duration_s
    return events


def _vector6(k: int, value: Any, what: str) -> FloatArray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise TimelineError(k, f"{what} must be 6 finite numbers, got {value!r}") from None
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise TimelineError(k, f"{what} must be 6 finite numbers, got {value!r}")
    return a


def _parse_event(k: int, ev: Any, tools: Sequence[str]) -> tuple[float, str, Any]:
    """One timeline event, checked (:class:`TimelineError` names its index)."""
    if not isinstance(ev, list | tuple) or len(ev) != 3:
        raise TimelineError(k, f"an event is (t_s, kind, value), got {ev!r}")
    t, kind, value = ev
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t) or t < 0:
        raise TimelineError(k, f"time must be a finite number >= 0, got {t!r}")
    if kind not in EVENT_KINDS:
        raise TimelineError(k, f"unknown kind {kind!r} (one of {', '.join(EVENT_KINDS)})")
    if kind == "button":
        if isinstance(value, bool) or not isinstance(value, int | str):
            raise TimelineError(k, "a button is a command name or a number")
        if isinstance(value, str) and not valid_command(value):
            raise TimelineError(k, f"unknown command {value!r}")
        if isinstance(value, int) and not 1 <= value <= 32:
            raise TimelineError(k, f"button numbers are 1..32, got {value}")
    elif kind == "frame":
        name = str(value)
        base = name.split(":", 1)[0]
        if not valid_command(f"frame:{name}"):
            raise TimelineError(k, f"unknown frame {value!r}")
        if base in ("tool", "base-aligned"):
            tool = name.split(":", 1)[1] if ":" in name else (tools[0] if tools else "")
            if tool not in tools:
                raise TimelineError(k, f"the model has no tool {tool!r} "
                                    f"(tools: {', '.join(tools) or 'none'})")
            value = f"{base}:{tool}"
    elif kind == "input":
        if value is not None:
            value = _vector6(k, value, "input")
            if np.abs(value).max() > 1.0:
                raise TimelineError(k, "input must be 6 finite numbers in [-1, 1]")
    elif kind == "wrench":
        value = _vector6(k, value, "wrench (f, m)")
    else:  # fault, clear-fault
        if not isinstance(value, list | tuple) or len(value) not in (2, 3) or any(
                isinstance(x, bool) or not isinstance(x, int) for x in value[1:]):
            raise TimelineError(k, f"{kind} is (kind, index[, counts]), got {value!r}")
        from robocrane.sim.faults import Fault

        try:  # (clearing needs no counts)
            Fault(value[0], value[1], (value[2] if len(value) > 2 else 0) if kind == "fault"
                  else 1)
        except RobocraneError as exc:
            raise TimelineError(k, str(exc)) from None
    return float(t), str(kind), value


def simulate(
    model: str | Path | Crane,
    timeline: Iterable[Sequence[Any]],
    duration_s: float = 5.0,
    payload_mass: float = 0.0,
    seed: int = 0,
    *,
    payload_com: Sequence[float] = (0.0, 0.0, 0.0),
    hw: str | Path | None = None,
    solver: Any = DEFAULT_SOLVER,
    settings: ControllerSettings | None = None,
    start_pose: Any = None,
    sim_payload_mass: float | None = None,
    on_controller: Callable[[Controller], None] | None = None,
    payload_size: Sequence[float] | None = None,
    record: str | Path | None = None,
    record_force: bool = False,
    replay: Any = None,
) -> Trace:
    """Run the controller on the simulated crane (see the module docstring).

    Args:
        model: crane model file, shipped name, or a loaded :class:`Crane`.
        timeline: events ``(t_s, kind, value)``.
        duration_s: simulated time to run [s].
        payload_mass: payload carried by the platform, known to the controller [kg].
        seed: seeds the simulated crane's noise generator.
        payload_com: its centre of mass in {P} [m].
        hw: hardware profile for the controller settings and the simulator
            (``hw/sim.toml`` when None).
        solver: QP solver profile name or file.
        settings: overrides the profile's controller settings.
        start_pose: where the simulated platform starts (home when None).
        sim_payload_mass: the payload actually hung in the simulation, when it
            differs from what the controller is told (robustness tests).
        on_controller: called with the controller before the run (instrumentation).
        payload_size: a box around the payload's centre of mass that the
            controller keeps clear of obstacles [m] (None: no payload geometry).
        record: write a session log (MCAP) of the run to this file.
        record_force: replace an existing log file.
        replay: a recorded session to play instead of a scripted operator
            (:class:`robocrane.apps.replay.ReplayScript`: its operator device, and the
            commands and simulator events at their cycles).

    Raises:
        RobocraneError: bad model, profile, timeline or arguments (before running).
    """
    from robocrane.devices.scripted import ScriptedOperatorInput
    from robocrane.hwprofile import load_hw_profile
    from robocrane.model import load_crane
    from robocrane.sim.options import SimOptions
    from robocrane.sim.plant import SimulatedCrane

    crane = model if isinstance(model, Crane) else load_crane(model)
    if not (isinstance(duration_s, int | float) and math.isfinite(duration_s) and duration_s > 0):
        raise RobocraneError(f"duration_s must be a positive number, got {duration_s!r}")
    profile = load_hw_profile() if hw is None else load_hw_profile(hw)
    if settings is None:
        settings = settings_from_profile(profile, crane)
    tools = tuple(sorted(crane.tools))
    events = _parse_timeline(timeline, tools, duration_s)
    com = np.asarray(payload_com, dtype=np.float64)
    sim = SimulatedCrane(crane, payload_mass=payload_mass if sim_payload_mass is None
                         else sim_payload_mass, payload_com=com, pose=start_pose,
                         seed=seed, options=SimOptions.from_profile(profile))
    # the scripted operator: inputs and joystick buttons on one timeline
    steps: list[tuple[float, Any, list[int]]] = []
    axes: Any = np.zeros(6)
    pressed: dict[int, float] = {}
    joystick = [(t, kind, v) for t, kind, v in events
                if kind == "input" or (kind == "button" and isinstance(v, int))]
    marks = sorted({0.0} | {t for t, _kind, _v in joystick}
                   | {t + BUTTON_PRESS_S for t, kind, _v in joystick if kind == "button"})
    for m in marks:
        for t, kind, v in joystick:
            if t == m and kind == "input":
                axes = v
            elif t == m:
                pressed[v] = t + BUTTON_PRESS_S
        buttons = sorted(b for b, until in pressed.items() if until > m + 1e-12)
        steps.append((m, axes, buttons))
    operator: Any = ScriptedOperatorInput(steps, sim.clock,
                                          timeout_s=settings.operator_timeout_s,
                                          packet_period_s=OPERATOR_PACKET_S)
    if replay is not None:
        operator = replay.operator(sim.clock)
    analog = profile.analog
    devices = Devices(drives=sim.drives, operator=operator, clock=sim.clock,
                      torque=sim.torque_output, analog=sim.analog,
                      force_channel=analog.force_sensor_channel,
                      load_cell_channels=tuple(analog.load_cell_channels),
                      load_cell_scale_v_per_n=analog.load_cell_scale_v_per_n,
                      load_cell_offset_v=analog.load_cell_offset_v)
    ctl = Controller(crane, devices, solver, settings, payload_mass, com,
                     None if payload_size is None else tuple(payload_size))  # type: ignore[arg-type]
    ctl.start()
    if on_controller is not None:
        on_controller(ctl)
    dt = settings.period_s
    n = round(duration_s / dt)
    rec = None
    if record is not None:
        from robocrane.apps.log.meta import session_metadata
        from robocrane.apps.log.recorder import SessionRecorder

        kind = "replay" if replay is not None else "simulate"
        meta = session_metadata(
            kind=kind, crane=crane, profile=profile,
            settings=settings, payload_mass=payload_mass, payload_com=com, solver=solver,
            seed=seed, start_pose=start_pose, payload_size=payload_size, duration_s=duration_s,
            timeline=events, sim_payload_mass=sim_payload_mass)
        rec = SessionRecorder(record, ctl, kind=kind, metadata=meta, plant=sim,
                              on_full="wait", force=record_force)
    tr = _Recorder(n)
    pending = [e for e in events if not (e[1] in ("input",) or (e[1] == "button"
                                                                and isinstance(e[2], int)))]
    j = 0
    try:
        for k in range(n):
            t = k * dt
            while j < len(pending) and pending[j][0] <= t + 1e-12:
                _apply(pending[j], ctl, sim, rec)
                j += 1
            if replay is not None:
                replay.before_step(k, ctl, sim, rec)
            st = ctl.step()
            tr.record(k, t, sim, ctl, st)
            if rec is not None:
                rec.record(st, tr.pose[k], tr.tens[k])
            sim.clock.sleep_until((k + 1) * dt)
    finally:
        report = rec.close() if rec is not None else None
    trace = tr.finish()
    trace.events = list(ctl.mode.events)
    trace.crane = crane
    trace.log = None if report is None else report.as_dict()
    return trace


def _apply(event: tuple[float, str, Any], ctl: Controller, sim: Any, rec: Any = None) -> None:
    """Apply a timeline event before the cycle's step (commands and simulator events are
    logged when ``rec`` records the run)."""
    _t, kind, value = event
    if kind in ("button", "frame"):
        name = str(value) if kind == "button" else f"frame:{value}"
        ok = ctl.command(name)
        if rec is not None:
            rec.command(name, ok, "script")
        return
    if kind == "wrench":
        sim.apply_external_wrench(value)
    elif kind == "fault":
        sim.inject_fault(str(value[0]), int(value[1]), counts=int(value[2]) if len(value) > 2
                         else 0)
    elif kind == "clear-fault":
        sim.clear_fault(str(value[0]), int(value[1]))
    if rec is not None:
        rec.sim_event(kind, value.tolist() if isinstance(value, np.ndarray) else list(value))


class _Recorder:
    def __init__(self, n: int) -> None:
        self.t = np.zeros(n)
        self.pose = np.zeros((n, 4, 4))
        self.est = np.zeros((n, 4, 4))
        self.cmd = np.zeros((n, 4, 4))
        self.lcmd = np.zeros((n, 6))
        self.lmeas = np.zeros((n, 6))
        self.tens = np.zeros((n, 6))
        self.fz = np.zeros(n)
        self.mode = np.zeros(n, dtype=np.int64)
        self.frac = np.zeros(n)
        self.margin = np.zeros(n)
        self.limiting = np.zeros(n, dtype=np.int64)
        self.active = np.zeros(n, dtype=np.int64)
        self.qp_ok = np.zeros(n, dtype=np.bool_)
        self.stale = np.zeros(n, dtype=np.bool_)
        self.fk_it = np.zeros(n, dtype=np.int64)
        self.timings = np.zeros((n, len(STAGES)))
        self.frame = np.zeros(n, dtype=np.int64)
        self.rate = np.zeros(n)
        self.fault: list[str] = [""] * n

    def record(self, k: int, t: float, sim: Any, ctl: Controller, st: StepStatus) -> None:
        self.t[k] = t
        self.pose[k] = sim.pose()
        self.est[k] = ctl.pose_est
        self.cmd[k] = ctl.pose_cmd
        self.lcmd[k] = ctl.lengths_cmd
        self.lmeas[k] = ctl.lengths_meas
        self.tens[k] = sim.tensions()
        self.fz[k] = st.force_z_n
        self.mode[k] = int(st.mode)
        self.frac[k] = st.step_fraction
        self.margin[k] = st.min_margin_n
        self.limiting[k] = st.limiting_cable
        self.active[k] = st.active
        self.qp_ok[k] = st.qp_ok
        self.stale[k] = st.stale_input
        self.fk_it[k] = st.fk_iterations
        self.timings[k] = st.timings_s
        self.frame[k] = st.frame
        self.rate[k] = st.rate
        self.fault[k] = st.fault

    def finish(self) -> Trace:
        names = np.array([m.label for m in sorted(Mode)])
        status = StatusTrace(self.frac, self.margin, self.limiting, self.active, self.qp_ok,
                             self.stale, self.fk_it, self.timings, self.fault, self.frame,
                             self.rate)
        return Trace(self.t, self.pose, self.est, self.cmd, self.lcmd, self.lmeas, self.tens,
                     self.fz, names[self.mode], status)
