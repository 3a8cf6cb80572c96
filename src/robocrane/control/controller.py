"""The teleoperation controller: one QP-based control cycle per :meth:`Controller.step`.

The cycle (DESIGN §4), each stage timed on the status:

1. **sense** — encoder counts → cable lengths (counter wrap unwrapped, jumps
   detected), the A/D → contact force Fz, the operator input, drive status;
2. **estimate** — forward kinematics warm-started from the last estimate, then
   **supervise** — the sensors against the model (named faults that stop all six);
3. **decide** — commands from buttons (edges), the mode logic, and the target
   twist: the operator's in the chosen frame scaled by the rate, the force
   mode's admittance along platform Z, or the home move;
4. **shape** — ruckig makes the target twist jerk-limited and keeps its direction
   (phase-synchronised), within the platform's acceleration and jerk limits;
5. **qp** — one QP in the platform twist that tracks the shaped twist and keeps
   every limit (:mod:`robocrane.control.core.qp`);
6. **check** — the exact tensions at the next commanded pose; the step is
   halved until they are within limits (an infeasible pose is never commanded);
   the set-points are that pose's cable lengths — what is driven is what was checked;
7. **output** — position or velocity set-points to the drives, or torques
   (:mod:`robocrane.control.torque`) to the D/A path.

The stages themselves are :class:`~robocrane.control.cycle.Cycle`'s; this module is
what surrounds them: the devices, the modes (:class:`~robocrane.control.modes.Mode`
says what each mode does, :data:`~robocrane.control.modes.COMMANDS` what each command
does), faults and the status.

``step()`` never raises and allocates nothing beyond what the device and
solver bindings do: work arrays are built in the constructor; an unexpected
exception from a device becomes a latched fault, as a NaN reading, an encoder
jump, a drive fault or stale forward kinematics do. A fault halts all six
winches together (synchronised stop) and stays latched until ``reset``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from robocrane.control.core import decide, sense, supervise
from robocrane.control.core.qp import STATUS_NAMES
from robocrane.control.core.shape import PROFILE_ERROR
from robocrane.control.cycle import Cycle, band_problems, payload_half_extents
from robocrane.control.modes import (
    FRAME_BASE_ALIGNED,
    FRAME_NAMES,
    FRAME_TOOL,
    FRAME_TWIST,
    MODE_NAMES,
    Mode,
    ModeState,
    numbers,
    valid_command,
)
from robocrane.control.settings import ControllerSettings
from robocrane.control.solvers import DEFAULT_SOLVER, QPSolver, SolverProfile, make_solver
from robocrane.control.torque import TorquePaths
from robocrane.crane import Crane
from robocrane.devices.interfaces import (
    AnalogInputs,
    Clock,
    DriveMode,
    DriveStatus,
    OperatorInputDevice,
    TorqueOutput,
    WinchDrives,
)
from robocrane.errors import RobocraneError
from robocrane.poses import pose_from_xyzrpy

FloatArray = NDArray[np.float64]

STOP_TIMEOUT_S = 3.0
"""A controlled stop (stop, servo-off) ends after this long at the latest; the drives
are then disabled once the synchronised halt has brought all six to rest, or after this
long again at the latest [s]."""
REST_TWIST = 1e-6
"""A twist component below this is at rest [m/s, rad/s] (the end of a controlled stop)."""
BOARD_SPEED_FACTOR = 1.5
"""Servo-board trapezoid speed limit relative to the model's cable speed limit."""
BOARD_ACCEL_FACTOR = 8.0
"""Servo-board trapezoid acceleration limit relative to the model's (the jerk-limited
profile is already within the model's limits; the board must not lag it)."""

STAGES = ("sense", "estimate", "supervise", "decide", "shape", "qp", "check", "output",
          "total")
(T_SENSE, T_ESTIMATE, T_SUPERVISE, T_DECIDE, T_SHAPE, T_QP, T_CHECK, T_OUTPUT,
 T_TOTAL) = range(len(STAGES))

BRAKE_ON = frozenset({supervise.SUP_STUCK, supervise.SUP_DIVERGENCE, supervise.SUP_DISAGREE})
"""Supervision faults that stop the winches with their brakes, not a profiled halt."""

_perf_counter = time.perf_counter


@dataclass
class Devices:
    """What the controller talks to (real hardware or the simulated crane)."""

    drives: WinchDrives
    operator: OperatorInputDevice
    clock: Clock
    torque: TorqueOutput | None = None
    analog: AnalogInputs | None = None
    force_channel: int | None = None
    load_cell_channels: tuple[int, ...] = ()
    load_cell_scale_v_per_n: float = 1e-3
    load_cell_offset_v: float = 0.0


@dataclass
class StepStatus:
    """What one cycle decided (mutated in place every cycle; copy what you keep).

    Attributes:
        t_s: clock time at the start of the cycle [s].
        mode: :class:`Mode`; ``frame``: command-frame code; ``rate``: cp.
        active: status bits of the active constraints (:meth:`active_names`; bit ``k``
            is :data:`~robocrane.control.core.qp.STATUS_NAMES` ``[k]``).
        min_margin_n: smallest tension margin at the commanded pose; ``limiting_cable``
            its cable (0-based).
        step_fraction: the fraction of the QP's step the exact check allowed.
        qp_ok: the QP returned a solution (else the step was zero).
        fk_iterations, fk_residual_m: the estimate's forward kinematics.
        force_z_n: the contact force reading [N].
        stale_input: the operator input was stale this cycle.
        fault: the latched fault's reason ("" when none).
        timings_s: per-stage durations (:data:`STAGES`) [s].
    """

    t_s: float = 0.0
    mode: Mode = Mode.OFF
    frame: int = 0
    rate: float = 0.0
    active: int = 0
    min_margin_n: float = 0.0
    limiting_cable: int = 0
    step_fraction: float = 1.0
    qp_ok: bool = True
    fk_iterations: int = 0
    fk_residual_m: float = 0.0
    force_z_n: float = 0.0
    stale_input: bool = True
    fault: str = ""
    timings_s: FloatArray = field(default_factory=lambda: np.zeros(len(STAGES)))

    def active_names(self) -> list[str]:
        """Names of the active constraints (and ``exact-check`` when the check shortened
        the step)."""
        return [name for k, name in enumerate(STATUS_NAMES) if self.active >> k & 1]

    def as_dict(self) -> dict[str, Any]:
        return {
            "t_s": self.t_s, "mode": MODE_NAMES[self.mode], "frame": FRAME_NAMES[self.frame],
            "rate": self.rate, "active": self.active_names(), "min_margin_n": self.min_margin_n,
            "limiting_cable": self.limiting_cable + 1, "step_fraction": self.step_fraction,
            "qp_ok": self.qp_ok, "fk_iterations": self.fk_iterations,
            "fk_residual_m": self.fk_residual_m, "force_z_n": self.force_z_n,
            "stale_input": self.stale_input, "fault": self.fault,
            "timings_us": dict(zip(STAGES, (self.timings_s * 1e6).tolist(), strict=True)),
        }


class Controller:
    """The control cycle on a crane model, a set of devices and a QP solver.

    Args:
        crane: the validated model.
        devices: drives, operator input, clock (and optionally torque output, A/D).
        solver: solver profile, or a profile name/path (``solvers/*.toml``).
        settings: controller settings (validated here).
        payload_mass, payload_com: the payload the controller compensates and
            checks tensions with [kg, m in {P}].
        payload_size: full sizes of a box around the payload's centre of mass
            [m] that must keep clear of obstacles (None: no payload geometry).

    Raises:
        RobocraneError: invalid settings, a model without limits, or devices
            that do not match (checked before the loop, never inside it).
    """

    def __init__(self, crane: Crane, devices: Devices,
                 solver: SolverProfile | str | QPSolver = DEFAULT_SOLVER,
                 settings: ControllerSettings | None = None, payload_mass: float = 0.0,
                 payload_com: tuple[float, float, float] | FloatArray = (0.0, 0.0, 0.0),
                 payload_size: tuple[float, float, float] | None = None) -> None:
        self.crane = crane
        self.devices = devices
        self.settings = s = settings or ControllerSettings()
        s.validate()
        if crane.limits is None or crane.winches is None or crane.encoders is None:
            raise RobocraneError("the crane model lacks limits, winches or encoders")
        if not (math.isfinite(payload_mass) and payload_mass >= 0.0):
            raise RobocraneError(f"payload mass must be finite and >= 0, got {payload_mass}")
        if payload_mass > crane.payload.max_mass_kg:
            raise RobocraneError(
                f"payload {payload_mass:g} kg is above the rating of model {crane.name!r} "
                f"({crane.payload.max_mass_kg:g} kg, payload.max_mass_kg)")
        if s.output == "torque" and devices.torque is None:
            raise RobocraneError("output 'torque' needs a torque output device")
        if devices.force_channel is not None and devices.analog is None:
            raise RobocraneError("a force-sensor channel needs analog inputs")
        if devices.load_cell_channels and (devices.analog is None
                                           or len(devices.load_cell_channels) != 6
                                           or devices.load_cell_scale_v_per_n == 0.0):
            raise RobocraneError("load cells need analog inputs, six channels and a scale")
        self.dt = s.period_s
        self.lim = lim = crane.limits
        self.payload_mass = float(payload_mass)
        qp_solver = (cast(QPSolver, solver) if hasattr(solver, "solve")
                     else make_solver(cast("SolverProfile | str", solver)))
        self.cycle = c = Cycle(
            crane, s, qp_solver, payload_mass, np.asarray(payload_com, dtype=np.float64),
            payload_half_extents(payload_size), force_channel=devices.force_channel,
            load_cells=(tuple(devices.load_cell_channels), devices.load_cell_offset_v,
                        devices.load_cell_scale_v_per_n),
            has_analog=devices.analog is not None)
        self.torque = TorquePaths(c, s, payload_mass)
        c.load_kernels(self.torque.kernel_calls())
        self.tools = tuple(sorted(crane.tools))
        self.force_law = decide.ForceLaw(s.force_gain(crane), s.force_integral_s,
                                         s.force_approach_speed_m_s, s.force_speed_m_s,
                                         self.dt,
                                         accel_m_s2=lim.platform_accel_m_s2)
        self.goal = np.array(crane.home)
        """The target pose of the go-to move (home: the model's home pose)."""
        self.mode = ModeState(rate=s.rate, rate_step=s.rate_step,
                              force_setpoint_n=s.force_setpoint_n,
                              stiffness_n_m=s.stiffness_n_m, stiffness_nm_rad=s.stiffness_nm_rad,
                              force_range_n=s.force_range_n,
                              tool=self.tools[0] if self.tools else "")
        # the state the rest of the project reads (views of the cycle's state)
        self.qp = c.qp
        self.profile = c.profile
        self.clearance = c.clearance
        self.pose_est, self.pose_cmd = c.pose_est, c.pose_cmd
        self.lengths_meas, self.lspeed_meas = c.lengths_meas, c.lspeed_meas
        self.t_meas, self.cells = c.t_meas, c.cells
        self.masses, self.coms, self.extra = c.masses, c.coms, c.extra
        self.axes, self.xi_des, self.target = c.axes, c.xi_des, c.target
        self.lengths_cmd = c.lengths_next
        """The set-points: the commanded pose's cable lengths [m]."""
        self.coulomb, self.viscous, self.torques = (self.torque.coulomb, self.torque.viscous,
                                                    self.torque.torques)
        self.board_v_counts = np.abs(c.cpm) * (lim.cable_speed_m_s * BOARD_SPEED_FACTOR)
        self.board_a_counts = np.abs(c.cpm) * (lim.cable_accel_m_s2 * BOARD_ACCEL_FACTOR)
        self.v_counts = np.zeros(6)
        self.status = StepStatus(rate=s.rate)
        # (the cycle writes its timings through a memoryview: Python floats in, no numpy
        # scalar machinery)
        self._timings = self.status.timings_s.data.cast("B").cast("d")
        self.drive_status = DriveStatus()
        self.buttons_prev: frozenset[int] = frozenset()
        self.auto_twist: FloatArray | None = None
        """A twist that replaces the operator's while set (an automatic procedure, e.g.
        the friction experiment)."""
        self.halted = False
        self.number = 0
        """Cycles run."""
        self._disable_at: float | None = None
        self._stopping_since = 0.0
        self._started = False

    # -- views the harnesses read -----------------------------------------------------------
    @property
    def qp_log(self) -> list[tuple[FloatArray, ...]] | None:
        """When a list: every cycle's QP ``(h, g, c, lower, upper)`` is appended (off by
        default; for the solver comparison)."""
        return self.cycle.qp_log

    @qp_log.setter
    def qp_log(self, log: list[tuple[FloatArray, ...]] | None) -> None:
        self.cycle.qp_log = log

    @property
    def n_clear(self) -> int:
        """Clearance rows in this cycle's QP."""
        return self.cycle.n_clear

    # -- lifecycle ---------------------------------------------------------------
    def start(self) -> None:
        """Read the encoders once, estimate the pose and get ready (drives stay off).

        The encoders count from the home pose (counts = counts_per_m·(L − L_home)).

        Raises:
            RobocraneError: the first reading is unusable (before the loop).
        """
        c = self.cycle
        self.devices.drives.read_counts(c.raw_counts)
        c.last_raw[:] = c.raw_counts
        c.counts[:] = _signed(c.raw_counts, c.bits)
        np.divide(c.counts, c.cpm, out=c.lengths_meas)
        c.lengths_meas += c.home_lengths
        res = self.crane.forward_kinematics(c.lengths_meas, self.crane.home)
        c.pose_est[:] = res.pose
        c.pose_cmd[:] = res.pose
        c.pose_guess[:] = res.pose
        c.lengths_prev[:] = c.lengths_meas
        c.hold_here()
        self._started = True

    def command(self, name: str) -> bool:
        """Apply a command now (buttons, the front panel, ``robocrane ctl``, scripts);
        returns whether it took effect (:attr:`refusal` says why not).

        A go-to target (``goto:X,Y,Z,RX,RY,RZ``) is refused unless it is in the crane's
        workspace: its exact tensions within the limits with the controller's payload,
        every attachment point below the upper plane by the safety distance. Servo on is
        refused while a stop's halt is still bringing the drums to rest.

        Raises:
            RobocraneError: an unknown command name.
        """
        before = self.mode.mode
        nxt = self.mode.next_mode(name)
        if (nxt is not None and nxt.moves and not before.moves and self._disable_at is not None
                and not self.drives_at_rest):
            # servo on starts from rest: not while the halt is still bringing drums to rest
            self.mode.refusal = f"{name}: the winches are still stopping"
            return False
        if name.startswith("goto:") and valid_command(name):
            reason = self.unreachable(pose_from_xyzrpy(*numbers(name[5:], 6) or ()))
            if reason:
                self.mode.refusal = f"{name}: {reason}"
                return False
        ok = self.mode.command(name, self.devices.clock.now(), self.tools)
        if ok and name == "reset":
            self.devices.drives.reset_faults()
        if ok:
            self._on_mode_change(before)
        return ok

    @property
    def refusal(self) -> str:
        """Why the last command was refused ("" when it took effect)."""
        return self.mode.refusal

    def unreachable(self, pose: FloatArray) -> str:
        """Why the platform cannot be commanded to ``pose`` ("" when it can): its exact
        tensions with the controller's payload, the upper plane's safety distance, and
        the band the QP keeps the tensions in there (the margin and what accelerating
        within the platform's limits may add or take)."""
        rep = self.crane.feasibility(pose, self.payload_mass, self.cycle.coms[1])
        problems = rep.problems()
        if not problems:
            lo, hi = self.cycle.tension_band(pose)
            problems += band_problems(rep.tensions, lo, hi)
        return "; ".join(problems)

    # -- the cycle ---------------------------------------------------------------
    def step(self) -> StepStatus:
        """Run one control cycle; never raises (faults are latched and reported)."""
        st = self.status
        t0 = _perf_counter()
        try:
            self._step(st, t0)
        except Exception as exc:  # a device or binding failed: stop everything, report
            self._fault(f"unexpected {type(exc).__name__}: {exc}")
        ms = self.mode
        st.mode = ms.mode
        st.frame = ms.frame
        st.rate = ms.rate
        st.fault = ms.fault_reason
        self._timings[T_TOTAL] = _perf_counter() - t0
        self.number += 1
        return st

    def _step(self, st: StepStatus, t0: float) -> None:
        clock = _perf_counter
        tm = self._timings
        dev = self.devices
        c = self.cycle
        if not self._started:
            self.start()
        st.t_s = now = dev.clock.now()
        # 1. sense
        drives = dev.drives
        drives.read_counts(c.raw_counts)
        if dev.analog is not None:
            dev.analog.read(c.analog_buf)
        op = dev.operator.read()
        ds = drives.status(self.drive_status)
        code = c.sense(ds.fault_flags, op.axes)
        st.force_z_n = fz = c.force_z_n
        st.stale_input = stale = op.stale or (now - op.t_s) > self.settings.operator_timeout_s
        mode = self.mode.mode
        if (code != sense.SENSE_OK or (c.drive_fault and mode != Mode.OFF)) \
                and not mode.latched:
            self._sense_fault(code, mode, ds)
        t1 = clock()
        tm[T_SENSE] = t1 - t0
        # 2. estimate
        accepted = c.estimate()
        st.fk_iterations = int(c.fk_info[1])
        st.fk_residual_m = resid = float(c.fk_info[2])
        if not accepted and not self.mode.mode.latched:
            self._fault(f"forward kinematics failed (residual {resid:.2e} m)")
        ts = clock()
        tm[T_ESTIMATE] = ts - t1
        # supervise: the sensors against the model (while the platform is under control)
        mode = self.mode.mode
        if mode.moves:
            sup = c.supervise(ds.saturated, ds.feedback_seq, mode.path == "setpoint",
                              self.settings.output != "torque")
            if sup:
                # a drive whose encoder cannot be trusted cannot halt along a profile (its
                # loop is blind): then the brakes stop all six at once
                self._fault(c.supervision_reason(sup), brake=sup in BRAKE_ON)
        t2 = clock()
        tm[T_SUPERVISE] = t2 - ts
        # 3. decide: buttons (press edges), then the desired twist
        buttons = op.buttons
        if buttons != self.buttons_prev:
            for b in buttons - self.buttons_prev:
                name = self.settings.buttons.get(b)
                if name is not None:
                    self.command(name)
            self.buttons_prev = buttons
        if self.mode.mode == Mode.STOPPING:
            self._stop_when_at_rest()  # (at rest last cycle: the stop's own mode now)
        mode = self.mode.mode
        if not mode.moves:
            self._idle_outputs(st)
            tm[T_DECIDE] = clock() - t2
            return
        if stale:  # (the sense stage copied the axes)
            c.axes[:] = 0.0
        frame = self._target(mode)
        t3 = clock()
        tm[T_DECIDE] = t3 - t2
        # 4. shape: the target jerk-limited, its direction kept, as the twist to track
        if c.shape(frame) == PROFILE_ERROR:
            self._fault("the twist profile rejected its input (not finite)")
            return
        if mode.force_control:
            # guarded approach, then admittance along platform Z: the operator keeps the
            # other five axes
            ms = self.mode
            v = self.force_law.speed(fz, ms.force_setpoint_n, ms.rate,
                                     self.settings.contact_force_n(ms.force_setpoint_n))
            decide.along_platform_z(c.xi_des, c.pose_cmd[:3, :3], v)
        t4 = clock()
        tm[T_SHAPE] = t4 - t3
        if mode.path == "torque":
            self._stiffness_cycle(st)
            st.timings_s[T_QP:T_OUTPUT] = 0.0
            tm[T_OUTPUT] = clock() - t4
            return
        # 5. qp at the commanded pose
        s = self.settings
        d_safe = s.force_clearance_m if mode.force_control else s.clearance_m
        st.qp_ok = ok = c.solve_qp(d_safe, self.number)
        t5 = clock()
        tm[T_QP] = t5 - t4
        # 6. exact check of the next commanded pose: its cable lengths are the set-points
        c.check(ok)
        t6 = clock()
        tm[T_CHECK] = t6 - t5
        st.step_fraction = frac = c.step_fraction
        if frac > 0.0:
            st.min_margin_n = c.min_margin_n
            st.limiting_cable = c.limiting_cable
        st.active = c.active_bits
        # 7. output
        if s.output == "position":
            # the boards' own trapezoid limits sit above the set-points' so they follow
            c.output_counts()
            drives.command_position(c.setpoint_counts, self.board_v_counts,
                                    self.board_a_counts)
        elif s.output == "velocity":
            np.multiply(c.lspeed_cmd, c.cpm, out=self.v_counts)
            drives.command_velocity_profile(self.v_counts, self.board_a_counts)
        else:
            torques = self.torque.setpoint_torques(s, c.lengths_next, c.lspeed_cmd,
                                                   c.laccel_cmd)
            assert dev.torque is not None
            dev.torque.write_torques(torques)
        tm[T_OUTPUT] = clock() - t6

    def _sense_fault(self, code: int, mode: Mode, ds: DriveStatus) -> None:
        """Latch the first failed plausibility check of the sense stage (in this order)."""
        c = self.cycle
        if code == sense.SENSE_JUMP:
            self._fault(f"encoder jump of {c.max_change_m:.3f} m in one cycle", brake=True)
        elif code == sense.SENSE_FORCE:
            self._fault(f"contact-force reading out of range ({c.force_z_n})")
        elif mode != Mode.OFF and ds.any_fault:
            # (disabled drives may report old faults; they are reset on servo-on)
            self._fault("drive fault: " + "; ".join(ds.describe()))
        elif code == sense.SENSE_AXES:
            self._fault("operator input is not finite")
        elif code == sense.SENSE_CELLS:
            self._fault("a load-cell reading is not finite")

    # -- decide ------------------------------------------------------------------------
    def _target(self, mode: Mode) -> int:
        """The mode's target into the cycle's ``target``; returns the frame it is a
        command of (``FRAME_TWIST`` when it is the platform twist itself)."""
        c = self.cycle
        if mode.twist == "target":
            self._target_move(mode)
            return FRAME_TWIST
        if mode.twist == "none":  # stopping: to rest
            c.target[:] = 0.0
            return FRAME_TWIST
        if self.auto_twist is not None:  # an automatic procedure drives (e.g. identification)
            c.target[:] = self.auto_twist
            return FRAME_TWIST
        ms = self.mode
        if ms.translate_only:
            ms.translate_axis = decide.translation_only(c.axes, ms.translate_axis)
        frame = ms.frame
        if (frame == FRAME_TOOL or frame == FRAME_BASE_ALIGNED) and ms.tool:
            tool = self.crane.tools[ms.tool]
            if not np.array_equal(tool, c.tool_pose):
                c.tool_pose[:] = tool
                c.frame = -1  # (another tool: the command is in other coordinates)
        c.operator_command(ms.rate)
        return frame

    def _target_move(self, mode: Mode) -> None:
        """Home and go-to: a proportional move to the goal pose; back to rate control
        once there."""
        ms = self.mode
        lim = self.lim
        if decide.target_twist(self.cycle.target, self.cycle.pose_cmd, self.goal, ms.rate,
                               self.settings.home_gain_1_s, lim.platform_speed_m_s,
                               lim.platform_angular_speed_rad_s):
            before = ms.mode
            ms.mode = Mode.RATE
            ms.events.append((self.status.t_s, f"{mode.label} reached -> rate"))
            self._on_mode_change(before)

    def _stop_when_at_rest(self) -> None:
        """Stopping: once the shaped and the commanded twist are zero (or after
        :data:`STOP_TIMEOUT_S` at the latest), the stop's own mode (its drives halt, then
        are disabled)."""
        ms = self.mode
        c = self.cycle
        at_rest = (bool(np.all(np.abs(c.shaped) < REST_TWIST))
                   and bool(np.all(np.abs(c.xi_prev) < REST_TWIST)))
        now = self.devices.clock.now()
        if at_rest or now - self._stopping_since >= STOP_TIMEOUT_S:
            ms.mode = ms.stop_to
            ms.events.append((now, f"at rest -> {ms.mode.label}"))
            self._on_mode_change(Mode.STOPPING)

    # -- the torque path's mode ---------------------------------------------------------
    def _stiffness_cycle(self, st: StepStatus) -> None:
        """Cartesian spring-damper about the reference pose, through a tension QP (D/A path)."""
        ms = self.mode
        torques, margin, cable = self.torque.stiffness(self.settings, ms.stiffness_n_m,
                                                       ms.stiffness_nm_rad)
        if self.devices.torque is None:
            self._fault("stiffness mode needs a torque output")
            return
        self.devices.torque.write_torques(torques)
        st.step_fraction = 1.0
        st.active = 0
        st.min_margin_n = margin
        st.limiting_cable = cable

    # -- idle, stop, faults -------------------------------------------------------------
    @property
    def disable_pending(self) -> bool:
        """After stop or servo-off: the synchronised halt is still running and the
        drives are not yet disabled (the cycle disables them when all six are at rest,
        or at :data:`STOP_TIMEOUT_S`)."""
        return self._disable_at is not None

    @property
    def drives_at_rest(self) -> bool:
        """By the last cycle's drive status: every drive off, or every drive halted (or
        off) with its trajectory complete."""
        ds = self.drive_status
        off = ds.mode == int(DriveMode.OFF)
        if bool(np.all(off)):
            return True
        return bool(np.all(ds.trajectory_complete)) and bool(np.all(
            (ds.mode == int(DriveMode.HALT)) | off))

    def _board_lag(self, twist: FloatArray) -> FloatArray | None:
        """How far behind a set-point moving with ``twist`` the boards' trapezoid
        profiles run, per cable [m] (position output; None otherwise): a profile that
        must be able to stop at its target trails it by ``v²/(2a) + v·dt/2`` at speed
        ``v``."""
        if self.settings.output != "position":
            return None
        c = self.cycle
        v = -(self.crane.structure_matrix(c.pose_est).T @ twist)
        a = self.board_a_counts / np.abs(c.cpm)
        return np.sign(v) * (v * v / (2.0 * a) + np.abs(v) * (c.dt / 2.0))

    def _idle_outputs(self, st: StepStatus) -> None:
        if self._disable_at is not None:
            if self.drives_at_rest or st.t_s >= self._disable_at:
                self.devices.drives.disable()
                self._disable_at = None
        st.step_fraction = 0.0
        st.active = 0
        c = self.cycle
        c.xi[:] = 0.0
        # keep the commanded pose on the estimate so servo-on starts where the platform is
        c.hold_here()
        self.torque.pose_ref[:] = c.pose_est

    def _output_halt(self, brake: bool = False) -> None:
        try:
            if brake:
                self.devices.drives.disable()
            else:
                self.devices.drives.halt_all()
        except Exception:
            pass
        self.halted = True

    def _fault(self, reason: str, brake: bool = False) -> None:
        """Latch a fault and stop all six winches together: a synchronised halt, or
        with ``brake`` the brakes at once (when a drive's own loop cannot be trusted)."""
        self.mode.fault(reason, self.status.t_s)
        self._output_halt(brake)

    def _on_mode_change(self, before: Mode) -> None:
        now = self.mode.mode
        d = self.devices.drives
        c = self.cycle
        if now == before:
            return
        if now.moves and not before.moves:
            # servo on: start from where the platform is, integrators empty, drives enabled
            c.hold_here()
            c.reset_supervision()
            self.torque.reset()
            self.torque.pose_ref[:] = c.pose_est
            self._disable_at = None
            d.reset_faults()
            d.enable()
            self.halted = False
        if now.path == "torque":
            self.torque.pose_ref[:] = c.pose_cmd
            d.select_torque_path()
        elif before.path == "torque" and now.path == "setpoint":
            # back to set-point control from where the platform is, moving as it moves
            # (the set-points then slow it within the limits: no jolt, no slack cable)
            twist = self.torque.twist_filtered.copy()
            c.hold_here(twist, self.torque.rate_filtered.copy(), self._board_lag(twist))
        if self.settings.output == "torque" and now.path == "setpoint":
            d.select_torque_path()
        if now == Mode.STOPPING:
            self._stopping_since = self.devices.clock.now()
            self._stop_when_at_rest()  # (already at rest: the stop's own mode at once)
            return
        if now.force_control and not before.force_control:
            # (from the platform's speed along its Z: the law's speed then changes within
            # the acceleration limit)
            self.force_law.reset(float(c.xi_prev[:3] @ c.pose_cmd[:3, 2]))
        if now == Mode.HOME:
            self.goal[:] = self.crane.home
        elif now == Mode.GOTO:
            self.goal[:] = pose_from_xyzrpy(*self.mode.goal_xyzrpy)
        if now.disables_drives:
            # the seed's termination: bring all six to rest together first, then remove
            # torque (braking a moving drum jolts the platform and can slacken a cable)
            d.halt_all()
            self._disable_at = self.devices.clock.now() + STOP_TIMEOUT_S


def _signed(raw: NDArray[np.int64], bits: int) -> NDArray[np.int64]:
    """Raw counter values as signed counts (the home pose is count 0)."""
    if bits >= 64:
        return raw.copy()
    half = 1 << (bits - 1)
    return np.where(raw >= half, raw - (1 << bits), raw).astype(np.int64)


__all__ = ["STAGES", "Controller", "Devices", "StepStatus"]
