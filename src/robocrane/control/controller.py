"""The teleoperation controller: one QP-based control cycle per :meth:`Controller.step`.

The cycle (DESIGN §4), each stage timed on the status:

1. **sense** — encoder counts → cable lengths (counter wrap unwrapped, jumps
   detected), the A/D → contact force Fz, the operator input, drive status;
2. **estimate** — forward kinematics warm-started from the last estimate;
3. **decide** — commands from buttons (edges), the mode logic, and the desired
   twist: the operator's in the chosen frame scaled by the rate, the force
   mode's admittance along platform Z, or the home move;
4. **qp** — one QP in the platform twist (:mod:`robocrane.control.qp`);
5. **check** — the exact tensions at the next commanded pose; the step is
   halved until they are within limits (an infeasible pose is never commanded);
6. **shape** — ruckig turns the commanded cable lengths into jerk-limited,
   phase-synchronised set-points;
7. **output** — position or velocity set-points to the drives, or torques
   (gravity-friction compensation plus a PD on the set-points, or the
   stiffness law through a tension QP) to the D/A path.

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
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane._jit import entry_point
from robocrane.control import cycle, kernels
from robocrane.control.clearance import ClearanceModel
from robocrane.control.commands import (
    FRAME_BASE_ALIGNED,
    FRAME_NAMES,
    FRAME_TOOL,
)
from robocrane.control.compensation import OMEGA_EPS_RAD_S, compensation_torques
from robocrane.control.cycle import StatePack
from robocrane.control.modes import MODE_NAMES, Mode, ModeState
from robocrane.control.profiles import PROFILE_ERROR, WinchProfiles
from robocrane.control.qp import (
    GROUPS,
    P_CLEARANCE,
    QP_OK,
    TwistQP,
    prepare_qp,
)
from robocrane.control.settings import ControllerSettings
from robocrane.control.solvers import (
    DEFAULT_SOLVER,
    INF,
    STATUS_OK,
    DaqpSolver,
    GoldfarbIdnaniSolver,
    QPSolver,
    SolverProfile,
    make_solver,
)
from robocrane.crane import Crane
from robocrane.devices.interfaces import (
    STOPPING_FAULTS,
    AnalogInputs,
    Clock,
    DriveMode,
    DriveStatus,
    OperatorInputDevice,
    TorqueOutput,
    WinchDrives,
)
from robocrane.errors import RobocraneError
from robocrane.poses import log_so3

FloatArray = NDArray[np.float64]

STOP_TIMEOUT_S = 3.0
"""After stop or servo-off, the drives are disabled once the synchronised halt has
brought all six to rest, or after this long at the latest [s]."""
BOARD_SPEED_FACTOR = 1.5
"""Servo-board trapezoid speed limit relative to the model's cable speed limit."""
BOARD_ACCEL_FACTOR = 8.0
"""Servo-board trapezoid acceleration limit relative to the model's (the jerk-limited
profile is already within the model's limits; the board must not lag it)."""
TENSION_KP = 0.5
"""Proportional gain of the load-cell tension loop (torque paths) [N/N]."""
TENSION_KI_1_S = 20.0
"""Integral gain of the load-cell tension loop [1/s]."""
TENSION_INT_LIMIT_N = 500.0
"""Anti-windup bound of the tension loop's integrator [N]."""

FK_TOL_M = 1e-10
"""Forward-kinematics tolerance of the estimate [m]."""
FK_MAX_ITERATIONS = 20
"""Newton iterations the estimate may take."""

STAGES = ("sense", "estimate", "decide", "qp", "check", "shape", "output", "total")

# the cycle's names as module globals: an enum member looked up on its class costs
# ~0.3 µs on the target machine (a global ~0.03 µs), a module attribute twice a global
_perf_counter = time.perf_counter
_OFF, _FORCE, _STIFFNESS, _HOME, _STOPPED, _FAULT = (
    Mode.OFF, Mode.FORCE, Mode.STIFFNESS, Mode.HOME, Mode.STOPPED, Mode.FAULT)
_SENSE_OK = kernels.SENSE_OK
_sense_stage = cycle.sense_stage
# offsets of the scalars the cycle reads from (or writes to) the packed float buffer
_F_SENSE_OUT = cycle.F_OFFSETS["sense_out"]
_F_FK_INFO = cycle.F_OFFSETS["fk_info"]
_F_QP_PARAMS = cycle.F_OFFSETS["qp_params"]
_F_STEP_INFO = cycle.F_OFFSETS["step_info"]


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
        active: bit mask of active QP constraint groups (:meth:`active_names`).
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
        """Names of the active constraint groups."""
        return sorted({GROUPS[i] for i in range(len(GROUPS)) if self.active >> i & 1})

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
        if s.output == "torque" and devices.torque is None:
            raise RobocraneError("output 'torque' needs a torque output device")
        if devices.force_channel is not None and devices.analog is None:
            raise RobocraneError("a force-sensor channel needs analog inputs")
        if devices.load_cell_channels and (devices.analog is None
                                           or len(devices.load_cell_channels) != 6
                                           or devices.load_cell_scale_v_per_n == 0.0):
            raise RobocraneError("load cells need analog inputs, six channels and a scale")
        self.dt = s.period_s
        lim = crane.limits
        self.lim = lim
        # the arrays the compiled stages use live in two contiguous buffers
        self.pack = pk = StatePack()
        self.cpm = pk.f("cpm", crane.encoders.counts_per_m)
        self.bits = crane.encoders.counter_bits
        self.home_lengths = pk.f("home_lengths", crane.cable_lengths(crane.home))
        self.masses = pk.f("masses", [crane.platform.mass_kg, float(payload_mass)])
        self.coms = pk.f("coms", np.vstack([crane.platform.com_m,
                                            np.asarray(payload_com, dtype=np.float64)]))
        self.payload_mass = float(payload_mass)
        plane_n, self.plane_d = crane.upper_plane()
        self.plane_n = pk.f("plane_n", plane_n)
        self.t_lo = crane.cables.t_min_n + crane.safety.tension_margin_n
        self.t_hi = crane.cables.t_max_n - crane.safety.tension_margin_n
        self.tools = tuple(sorted(crane.tools))
        self.mode = ModeState(rate=s.rate, rate_step=s.rate_step,
                              tool=self.tools[0] if self.tools else "")
        self.qp = TwistQP(solver if hasattr(solver, "solve") else
                          make_solver(solver),  # type: ignore[arg-type]
                          arrays=(pk.f("h"), pk.f("g"), pk.f("c"), pk.f("lower"),
                                  pk.f("upper")))
        self.qp_log: list[tuple[FloatArray, ...]] | None = None
        # the compiled in-house solver is called from the compiled QP preparation; its
        # solution and workspaces move into the pack
        self._gi = self.qp.solver if isinstance(self.qp.solver, GoldfarbIdnaniSolver) else None
        if self._gi is not None:
            gi = self._gi
            gi.x = self.qp.x = pk.f("x", gi.x)
            gi.ws = pk.f("gi_ws", gi.ws)
            gi.iws = pk.i("gi_iws", gi.iws)
            gi.scratch = pk.f("gi_scratch", gi.scratch)
            gi.settings = pk.f("gi_settings", gi.settings)
        self._x = pk.f("x")
        self.weights = pk.f("weights", s.qp.tracking)
        # (its targets: the check stage's lengths_next and lspeed_target, bound once)
        self.profiles = WinchProfiles(crane, self.dt, state=pk.f("sp_state"),
                                      targets=(pk.f("lengths_next"), pk.f("lspeed_target")))
        payload_half = None if payload_size is None else np.asarray(payload_size, float) / 2.0
        if payload_half is not None and (payload_half.shape != (3,) or
                                         not np.all(payload_half > 0)):
            raise RobocraneError(f"payload_size must be 3 positive sizes, got {payload_size}")
        self.clearance = ClearanceModel(crane, payload_half, self.coms[1],
                                        every=s.clearance_every, period_s=self.dt)
        w = crane.winches
        self.w_radius = np.array(w.drum_radius_m)
        self.w_ratio = np.array(w.gear_ratio)
        self.w_inertia = np.array(w.inertia_kg_m2)
        self.w_limit = np.array(w.torque_limit_nm)
        self.coulomb = np.array(s.friction_coulomb_nm or w.coulomb_friction_nm, dtype=np.float64)
        self.viscous = np.array(s.friction_viscous_nm_s or w.viscous_friction_nm_s,
                                dtype=np.float64)
        self._alloc()
        self.qp_params = pk.f("qp_params", [
            s.qp.smoothness, s.qp.slack, s.qp.regularisation, s.qp.damper_gain, self.dt,
            self.t_lo, self.t_hi, lim.cable_speed_m_s, lim.cable_accel_m_s2,
            crane.safety.min_plane_distance_m, s.clearance_m, lim.platform_speed_m_s,
            lim.platform_angular_speed_rad_s, s.qp.direction_weight])
        pk.f("base_points", crane.base_points)
        pk.f("platform_points", crane.platform_points)
        pk.f("gravity", crane.gravity)
        sc = pk.f("scalars")
        sc[cycle.SC_T_MIN] = crane.cables.t_min_n
        sc[cycle.SC_T_MAX] = crane.cables.t_max_n
        sc[cycle.SC_D_MIN] = crane.safety.min_plane_distance_m
        sc[cycle.SC_PLANE_D] = self.plane_d
        sc[cycle.SC_FK_TOL] = FK_TOL_M
        sc[cycle.SC_FK_MAX_RES] = s.fk_max_residual_m
        sc[cycle.SC_V_PLAT] = lim.platform_speed_m_s
        sc[cycle.SC_W_PLAT] = lim.platform_angular_speed_rad_s
        isc = pk.i("iscalars")
        isc[cycle.IS_BITS] = self.bits
        isc[cycle.IS_N_CELLS] = len(self.cells)
        isc[cycle.IS_MAX_HALVINGS] = s.max_halvings
        isc[cycle.IS_FK_MAX_IT] = FK_MAX_ITERATIONS
        self.board_v_counts = np.abs(self.cpm) * (lim.cable_speed_m_s * BOARD_SPEED_FACTOR)
        self.board_a_counts = np.abs(self.cpm) * (lim.cable_accel_m_s2 * BOARD_ACCEL_FACTOR)
        self.status = StepStatus(rate=s.rate)
        # the cycle writes its timings and reads the packed scalars through memoryviews
        # (Python floats in and out, without numpy's scalar machinery)
        self._timings = self.status.timings_s.data.cast("B").cast("d")
        self._fview = pk.fbuf.data.cast("B").cast("d")
        # the stages that take only the controller's own arguments are called through
        # their compiled entry points (see entry_point); the sense stage takes
        # the devices' arrays and keeps numba's dispatch
        fb, ib = pk.fbuf, pk.ibuf
        self._estimate_stage = entry_point(cycle.estimate_stage, fb, ib)
        self._twist_stage = entry_point(cycle.twist_stage, fb, 0.0, 0)
        self._qp_stage = entry_point(cycle.qp_stage, fb, ib, 0, False)
        self._check_stage = entry_point(cycle.check_stage, fb, ib, False)
        self._output_stage = entry_point(cycle.output_stage, fb, ib)
        self._damper_gain = s.qp.damper_gain
        self._load_kernels()
        self._started = False

    # -- construction ------------------------------------------------------------
    def _load_kernels(self) -> None:
        """Load (or compile) the kernels of the cycle's rarer paths now — the torque
        output, the stiffness mode, set-points from other lengths — for the arguments
        those paths pass: numba loads each on its first call otherwise, milliseconds
        inside the cycle that first takes the path."""
        c = self.crane
        s = self.settings
        calls: tuple[tuple[Any, tuple[Any, ...]], ...] = (
            (kernels.tension_state, (
                self.pose_cmd, c.base_points, c.platform_points, c.gravity, self.masses,
                self.coms, self.extra, self.w_mat, self.lengths_cmd, self.tens_des, self.j_t,
                self.ws_state)),
            (kernels.check_step, (
                self.pose_ref, self.xi_des, self.dt, c.base_points, c.platform_points,
                c.gravity, self.masses, self.coms, self.extra, c.cables.t_min_n,
                c.cables.t_max_n, self.plane_n, self.plane_d, c.safety.min_plane_distance_m,
                s.max_halvings, self.pose_next, self.tensions_next, self.ws_check)),
            (compensation_torques, (
                self.tens_des, self.lspeed_meas, self.lspeed_cmd, self.w_radius, self.w_ratio,
                self.w_inertia, self.coulomb, self.viscous, OMEGA_EPS_RAD_S, self.w_limit,
                self.torques)),
            (kernels.setpoint_counts, (
                self.lengths_meas, self.home_lengths, self.cpm, self.bits,
                self.setpoint_counts)),
        )
        for fn, args in calls:
            entry_point(fn, *args)

    def _alloc(self) -> None:
        pk = self.pack
        z6 = lambda: np.zeros(6)  # noqa: E731
        home = self.crane.home
        self.raw_counts = pk.i("raw_counts")
        self.counts = pk.i("counts")
        self.prev_counts = np.zeros(6, dtype=np.int64)
        self.last_raw = pk.i("last_raw")
        self.lengths_meas = pk.f("lengths_meas")
        self.lengths_prev = pk.f("lengths_prev")
        self.lspeed_meas = pk.f("lspeed_meas")
        self.pose_est = pk.f("pose_est", home)
        self.pose_guess = pk.f("pose_guess", home)
        self.pose_cmd = pk.f("pose_cmd", home)
        self.pose_next = pk.f("pose_next", home)
        self.pose_ref = np.array(home)  # stiffness-mode reference
        self.twist_est = z6()
        self.xi_des = pk.f("xi_des")
        self.xi_prev = pk.f("xi_prev")
        self.xi = pk.f("xi")
        self.lspeed_cmd = pk.f("lspeed_cmd")
        self.lspeed_prev = pk.f("lspeed_prev")
        self._lspeed_target = pk.f("lspeed_target")  # lspeed_cmd snapped (check stage)
        self.lengths_cmd = pk.f("lengths_cmd")
        self.lengths_next = pk.f("lengths_next")
        self.setpoint_counts = pk.i("setpoint_counts")
        self.v_counts = z6()
        self.a_counts = z6()
        self.torques = z6()
        self.tensions_cmd = pk.f("tensions_cmd")
        self.tensions_next = pk.f("tensions_next")
        self.tens_des = z6()
        self.w_mat = pk.f("w_mat")
        self.j_t = pk.f("j_t")
        self.attach_r = pk.f("attach_r")
        self.plane_dist = pk.f("plane_dist")
        self.extra = pk.f("extra")
        self.ws_state = pk.f("ws_state")
        self.ws_check = pk.f("ws_check")
        self.step_info = pk.f("step_info")
        self.clear_grad = pk.f("clear_grad")
        self.clear_d = pk.f("clear_d")
        self.n_clear = 0
        self.cycle = 0
        self.analog_buf = pk.f("analog_buf")
        self.sense_out = pk.f("sense_out")
        self.axes = pk.f("axes")
        self.fk_info = pk.f("fk_info")
        self.buttons_prev: frozenset[int] = frozenset()
        self.drive_status = DriveStatus()
        self.halted = False
        self.tool_pose = pk.f("tool_pose", np.eye(4))
        self.e6 = z6()
        self._tension_qp: DaqpSolver | None = None
        self.tau_int = np.zeros(6)
        self._disable_at: float | None = None
        self.t_int = np.zeros(6)
        self.t_meas = pk.f("t_meas", np.nan)
        self.t_lo_est = pk.f("t_lo_est")
        self.t_hi_est = pk.f("t_hi_est")
        cells = np.array(self.devices.load_cell_channels, dtype=np.int64)
        self.cells = pk.i("cells")[: len(cells)]
        self.cells[:] = cells
        self.use_cells = bool(len(self.cells))
        fs = self.crane.force_sensor
        fc = self.devices.force_channel
        self._fs_channel = -1 if fc is None or fs is None else int(fc)
        self._fs_offset = fs.offset_v if fs else 0.0
        self._fs_scale = fs.scale_v_per_m if fs else 1.0
        self._fs_stiffness = fs.stiffness_n_m if fs else 0.0
        self.auto_twist: FloatArray | None = None
        dev = self.devices
        self.sense_params = pk.f("sense_params", [
            self.dt, self.settings.encoder_jump_m, self.settings.force_range_n,
            float(self._fs_channel), self._fs_offset, self._fs_scale, self._fs_stiffness,
            dev.load_cell_offset_v, dev.load_cell_scale_v_per_n,
            1.0 if dev.analog is not None else 0.0, float(int(STOPPING_FAULTS))])

    # -- lifecycle ---------------------------------------------------------------
    def start(self) -> None:
        """Read the encoders once, estimate the pose and get ready (drives stay off).

        The encoders count from the home pose (counts = counts_per_m·(L − L_home)).

        Raises:
            RobocraneError: the first reading is unusable (before the loop).
        """
        d = self.devices.drives
        d.read_counts(self.raw_counts)
        self.last_raw[:] = self.raw_counts
        self.counts[:] = _signed(self.raw_counts, self.bits)
        np.divide(self.counts, self.cpm, out=self.lengths_meas)
        self.lengths_meas += self.home_lengths
        res = self.crane.forward_kinematics(self.lengths_meas, self.crane.home)
        self.pose_est[:] = res.pose
        self.pose_cmd[:] = res.pose
        self.pose_guess[:] = res.pose
        self.lengths_prev[:] = self.lengths_meas
        self.prev_counts[:] = self.counts
        self.profiles.reset(self.lengths_meas)
        self._started = True

    def command(self, name: str) -> bool:
        """Apply a mode command now (front panel, scripts); returns whether it took effect."""
        before = self.mode.mode
        ok = self.mode.command(name, self.devices.clock.now(), self.tools)
        if ok and name == "reset":
            self.devices.drives.reset_faults()
        if ok:
            self._on_mode_change(before)
        return ok

    # -- the cycle ---------------------------------------------------------------
    def step(self) -> StepStatus:
        """Run one control cycle; never raises (faults are latched and reported)."""
        st = self.status
        t0 = _perf_counter()
        try:
            self._step(st, t0)
        except Exception as exc:  # a device or binding failed: stop everything, report
            self._fault(f"unexpected {type(exc).__name__}: {exc}")
            self._output_halt()
        ms = self.mode
        st.mode = ms.mode
        st.frame = ms.frame
        st.rate = ms.rate
        st.fault = ms.fault_reason
        self._timings[7] = _perf_counter() - t0
        self.cycle += 1
        return st

    def _step(self, st: StepStatus, t0: float) -> None:
        # (the hot path: module-level names instead of enum and module attribute
        # lookups, scalars read through memoryviews of the packed buffers and written
        # through one of the timings; each costs a fraction of a numpy scalar access)
        clock = _perf_counter
        tm = self._timings
        fv = self._fview
        dev = self.devices
        if not self._started:
            self.start()
        st.t_s = now = dev.clock.now()
        # 1. sense
        drives = dev.drives
        drives.read_counts(self.raw_counts)
        analog = dev.analog
        if analog is not None:
            analog.read(self.analog_buf)
        op = dev.operator.read()
        ds = drives.status(self.drive_status)
        pk = self.pack
        fb = pk.fbuf
        ib = pk.ibuf
        code = _sense_stage(fb, ib, ds.fault_flags, op.axes)
        st.force_z_n = fz = fv[_F_SENSE_OUT + 1]
        st.stale_input = stale = op.stale or (now - op.t_s) > self.settings.operator_timeout_s
        mode = self.mode.mode
        if (code != _SENSE_OK or (fv[_F_SENSE_OUT + 2] != 0.0 and mode != _OFF)) and \
                mode != _FAULT and mode != _STOPPED:
            self._sense_fault(code, mode, fv[_F_SENSE_OUT], fz, ds)
        t1 = clock()
        tm[0] = t1 - t0
        # 2. estimate
        # (the guess moves to the estimate when it converged or its residual is small)
        accepted = self._estimate_stage(fb, ib)
        st.fk_iterations = int(fv[_F_FK_INFO + 1])
        st.fk_residual_m = resid = fv[_F_FK_INFO + 2]
        if not accepted:
            mode = self.mode.mode
            if mode != _FAULT and mode != _STOPPED:
                self._fault(f"forward kinematics failed (residual {resid:.2e} m)")
        t2 = clock()
        tm[1] = t2 - t1
        # 3. decide: buttons (press edges), then the desired twist
        buttons = op.buttons
        if buttons != self.buttons_prev:
            for b in buttons - self.buttons_prev:
                name = self.settings.buttons.get(b)
                if name is not None:
                    self.command(name)
            self.buttons_prev = buttons
        mode = self.mode.mode
        if mode == _OFF or mode == _STOPPED or mode == _FAULT:
            self._idle_outputs(st)
            tm[2] = clock() - t2
            return
        if stale:  # (the sense stage copied the axes)
            self.axes[:] = 0.0
        self._desired_twist(mode, fz)
        t3 = clock()
        tm[2] = t3 - t2
        if mode == _STIFFNESS:
            self._stiffness_cycle(st)
            st.timings_s[3:7] = 0.0
            tm[6] = clock() - t3
            return
        # 4. qp at the commanded pose
        s = self.settings
        fv[_F_QP_PARAMS + P_CLEARANCE] = d_safe = (s.force_clearance_m if mode == _FORCE
                                                   else s.clearance_m)
        self.n_clear = self.clearance.track(self.pose_cmd, self.xi, self.cycle,
                                            self.clear_grad, self.clear_d, d_safe,
                                            self._damper_gain)
        if self._gi is not None:
            ok = self._qp_stage(fb, ib, self.n_clear, self.use_cells) == QP_OK
            if self.qp_log is not None:  # recording for the solver comparison (off by default)
                q = self.qp
                self.qp_log.append((q.h.copy(), q.g.copy(), q.c.copy(), q.lower.copy(),
                                    q.upper.copy()))
        else:
            ok = self._qp_generic()
        st.qp_ok = ok
        t4 = clock()
        tm[3] = t4 - t3
        # 5.-7. exact check of the next commanded pose; shape: the profiles towards
        # lengths_next (the checked pose's cable lengths) and lspeed_target (the snapped
        # cable speeds), the generator's bound targets; output
        position = s.output == "position"
        self._check_stage(fb, ib, ok)
        t5 = clock()
        code = self.profiles.advance()
        t6 = clock()
        st.step_fraction = frac = fv[_F_STEP_INFO]
        if frac > 0.0:
            st.min_margin_n = fv[_F_STEP_INFO + 1]
            st.limiting_cable = int(fv[_F_STEP_INFO + 2])
        active = int(fv[_F_STEP_INFO + 3])
        if frac < 1.0:
            active |= 1 << 6
        st.active = active
        tm[4] = t5 - t4
        tm[5] = t6 - t5
        if code == PROFILE_ERROR:
            self._fault("profile generator rejected its input")
            self._output_halt()
            return
        if position:
            # the boards' own trapezoid limits sit above the profile's so they follow it
            self._output_stage(fb, ib)  # the profile's set-points -> counts
            drives.command_position(self.setpoint_counts, self.board_v_counts,
                                    self.board_a_counts)
        else:
            self._output()
        tm[6] = clock() - t6

    def _qp_generic(self) -> bool:
        """The QP stage with a solver other than the compiled ``gi``: the compiled
        preparation, then the solver's own call."""
        c = self.crane
        q = self.qp
        sstate = prepare_qp(self.pose_cmd, c.base_points, c.platform_points, c.gravity,
                            self.masses, self.coms, self.extra, self.w_mat,
                            self.lengths_cmd, self.tensions_cmd, self.j_t, self.ws_state,
                            self.plane_n, self.plane_d, self.attach_r, self.plane_dist,
                            self.t_meas, self.use_cells, self.t_lo_est, self.t_hi_est,
                            q.h, q.g, q.c, q.l, q.u, q.lb, q.ub, self.xi_des, self.xi_prev,
                            self.lspeed_prev, self.clear_grad, self.clear_d, self.n_clear,
                            self.weights, self.qp_params)
        if self.qp_log is not None:
            self.qp_log.append((q.h.copy(), q.g.copy(), q.c.copy(), q.lower.copy(),
                                q.upper.copy()))
        ok = sstate == kernels.STATE_OK and q.solve() == STATUS_OK
        if ok:
            self.xi[:] = q.x[:6]
        else:
            self.xi[:] = 0.0
        self._x[:] = q.x  # (the check stage reads the solution from the pack)
        return ok

    def _sense_fault(self, code: int, mode: Mode, jump: float, fz: float,
                     ds: DriveStatus) -> None:
        """Latch the first failed plausibility check of the sense stage (in this order)."""
        if code == kernels.SENSE_JUMP:
            self._fault(f"encoder jump of {jump:.3f} m in one cycle")
        elif code == kernels.SENSE_FORCE:
            self._fault(f"contact-force reading out of range ({fz})")
        elif mode != _OFF and ds.any_fault:
            # (disabled drives may report old faults; they are reset on servo-on)
            self._fault("drive fault: " + "; ".join(ds.describe()))
        elif code == kernels.SENSE_AXES:
            self._fault("operator input is not finite")
        elif code == kernels.SENSE_CELLS:
            self._fault("a load-cell reading is not finite")

    # -- decide helpers ------------------------------------------------------------
    def _desired_twist(self, mode: Mode, fz: float) -> None:
        if mode == _HOME:
            self._home_twist()
            return
        if self.auto_twist is not None:  # an automatic procedure drives (e.g. identification)
            self.xi_des[:] = self.auto_twist
            return
        ms = self.mode
        if ms.translate_only:
            self.axes[3:] = 0.0
            if ms.translate_axis < 0:
                k = int(np.argmax(np.abs(self.axes[:3])))
                if abs(self.axes[k]) > 0.05:
                    ms.translate_axis = k
            for i in range(3):
                if i != ms.translate_axis:
                    self.axes[i] = 0.0
        frame = ms.frame
        if (frame == FRAME_TOOL or frame == FRAME_BASE_ALIGNED) and ms.tool:
            self.tool_pose[:] = self.crane.tools[ms.tool]
        # operator_twist on the pack (axes, pose_cmd, tool_pose -> xi_des)
        self._twist_stage(self.pack.fbuf, ms.rate, frame)
        if mode == _FORCE:
            # admittance along platform Z: the operator keeps the other five axes
            s = self.settings
            rot = self.pose_cmd[:3, :3]
            z = rot[:, 2]
            v_adm = s.force_gain_m_s_per_n * (s.force_setpoint_n - fz)
            v_adm = max(-s.force_speed_m_s, min(s.force_speed_m_s, v_adm))
            along = float(self.xi_des[:3] @ z)
            self.xi_des[:3] += (v_adm - along) * z

    def _home_twist(self) -> None:
        """Home mode: a proportional move to home, capped by the rate-scaled speed limits."""
        s = self.settings
        lim = self.lim
        ms = self.mode
        err_p = self.crane.home[:3, 3] - self.pose_cmd[:3, 3]
        err_r = log_so3(self.crane.home[:3, :3] @ self.pose_cmd[:3, :3].T)
        dp = float(np.linalg.norm(err_p))
        dr = float(np.linalg.norm(err_r))
        if dp < 1e-3 and dr < 1e-3:
            before = ms.mode
            ms.mode = Mode.RATE
            ms.events.append((self.status.t_s, "home reached -> rate"))
            self._on_mode_change(before)
            self.xi_des[:] = 0.0
            return
        rate = max(ms.rate, 0.2)
        v = min(s.home_gain_1_s * dp, rate * lim.platform_speed_m_s)
        w = min(s.home_gain_1_s * dr, rate * lim.platform_angular_speed_rad_s)
        self.xi_des[:3] = err_p * (v / dp) if dp > 0 else 0.0
        self.xi_des[3:] = err_r * (w / dr) if dr > 0 else 0.0

    # -- outputs -----------------------------------------------------------------
    def _output(self) -> None:
        prof = self.profiles
        dev = self.devices
        out = self.settings.output
        if out == "position":
            # the boards' own trapezoid limits sit above the profile's so they follow it
            self._setpoint_counts(prof.position)
            dev.drives.command_position(self.setpoint_counts, self.board_v_counts,
                                        self.board_a_counts)
        elif out == "velocity":
            np.multiply(prof.velocity, self.cpm, out=self.v_counts)
            dev.drives.command_velocity_profile(self.v_counts, self.board_a_counts)
        else:
            self._torque_output(prof.position, prof.velocity, prof.acceleration)

    def _setpoint_counts(self, lengths: FloatArray) -> None:
        if lengths is self.profiles.position:  # (the pack's view)
            cycle.output_stage(self.pack.fbuf, self.pack.ibuf)
        else:
            kernels.setpoint_counts(lengths, self.home_lengths, self.cpm, self.bits,
                                    self.setpoint_counts)

    def _torque_output(self, l_sp: FloatArray, v_sp: FloatArray, a_sp: FloatArray) -> None:
        """Tcomp at the set-point pose plus a cable-space PD on the set-points."""
        c = self.crane
        kernels.tension_state(self.pose_cmd, c.base_points, c.platform_points, c.gravity,
                              self.masses, self.coms, self.extra, self.w_mat, self.lengths_cmd,
                              self.tens_des, self.j_t, self.ws_state)
        # PD in cable space: a longer cable than the set-point needs more haul-in tension;
        # gains from the bandwidth on a sixth of the suspended mass per cable
        m_cable = self.crane.total_mass(self.payload_mass) / 6.0
        wn = 2.0 * math.pi * self.settings.torque_bandwidth_hz
        k_p = m_cable * wn * wn
        d_p = 2.0 * self.settings.torque_damping_ratio * m_cable * wn
        err = self.e6
        np.subtract(self.lengths_meas, l_sp, out=err)
        ki = self.settings.torque_integral_1_s
        if ki > 0.0:
            self.tau_int += (ki * self.dt) * err
        self.tens_des += k_p * (err + self.tau_int) + d_p * (self.lspeed_meas - v_sp)
        self._tension_loop()
        compensation_torques(self.tens_des, v_sp, a_sp, self.w_radius, self.w_ratio,
                             self.w_inertia, self.coulomb, self.viscous, OMEGA_EPS_RAD_S,
                             self.w_limit, self.torques)
        assert self.devices.torque is not None
        self.devices.torque.write_torques(self.torques)

    def _tension_loop(self) -> None:
        """With load cells: PI on the measured tensions so that winch friction (stiction)
        does not stand between the commanded and the real cable tension."""
        if not len(self.cells):
            return
        err = self.e6
        np.subtract(self.tens_des, self.t_meas, out=err)
        self.t_int += (TENSION_KI_1_S * self.dt) * err
        np.clip(self.t_int, -TENSION_INT_LIMIT_N, TENSION_INT_LIMIT_N, out=self.t_int)
        self.tens_des += TENSION_KP * err
        self.tens_des += self.t_int

    def _stiffness_cycle(self, st: StepStatus) -> None:
        """Cartesian spring-damper about the reference pose, through a tension QP (D/A path)."""
        c = self.crane
        s = self.settings
        dt = self.dt
        # the operator moves the reference (rate control of the spring's anchor)
        kernels.check_step(self.pose_ref, self.xi_des, dt, c.base_points, c.platform_points,
                           c.gravity, self.masses, self.coms, self.extra, c.cables.t_min_n,
                           c.cables.t_max_n, self.plane_n, self.plane_d,
                           c.safety.min_plane_distance_m, s.max_halvings, self.pose_next,
                           self.tensions_next, self.ws_check)
        self.pose_ref[:] = self.pose_next
        # twist estimate from the measured cable speeds: ξ = −W⁻ᵀ L̇
        kernels.tension_state(self.pose_est, c.base_points, c.platform_points, c.gravity,
                              self.masses, self.coms, self.extra, self.w_mat, self.lengths_cmd,
                              self.tensions_cmd, self.j_t, self.ws_state)
        try:
            self.twist_est[:] = np.linalg.solve(self.w_mat.T, -self.lspeed_meas)
        except np.linalg.LinAlgError:
            self.twist_est[:] = 0.0
        e_p = self.pose_ref[:3, 3] - self.pose_est[:3, 3]
        e_r = log_so3(self.pose_ref[:3, :3] @ self.pose_est[:3, :3].T)
        m = c.total_mass(self.payload_mass)
        kt, kr = s.stiffness_n_m, s.stiffness_nm_rad
        dtr = 2.0 * s.damping_ratio * math.sqrt(kt * m)
        drr = 2.0 * s.damping_ratio * math.sqrt(kr * max(m, 1.0))
        w_ctrl = np.concatenate([kt * e_p - dtr * self.twist_est[:3],
                                 kr * e_r - drr * self.twist_est[3:]])
        # cables must supply W t = −w_gravity + w_ctrl
        w_des = w_ctrl + self.w_mat @ self.tensions_cmd  # tensions_cmd balance gravity
        self._solve_tensions(w_des)
        m_lo = self.tens_des - c.cables.t_min_n
        self._tension_loop()
        np.clip(self.tens_des, c.cables.t_min_n, c.cables.t_max_n, out=self.tens_des)
        self.lspeed_cmd[:] = 0.0
        compensation_torques(self.tens_des, self.lspeed_meas, self.lspeed_cmd, self.w_radius,
                             self.w_ratio, self.w_inertia, self.coulomb, self.viscous,
                             OMEGA_EPS_RAD_S, self.w_limit, self.torques)
        if self.devices.torque is None:
            self._fault("stiffness mode needs a torque output")
            self._output_halt()
            return
        self.devices.torque.write_torques(self.torques)
        st.step_fraction = 1.0
        st.active = 0
        k = int(np.argmin(m_lo))
        st.min_margin_n = float(m_lo[k])
        st.limiting_cable = k

    def _solve_tensions(self, w_des: FloatArray) -> None:
        """``min ‖W t − w_des‖²`` with ``t_min + margin ≤ t ≤ t_max − margin`` (a small QP)."""
        if self._tension_qp is None:
            # bounds only; one free dummy row because DAQP's update needs a non-empty A
            self._tension_qp = DaqpSolver()
            self._tq_lb = np.array([self.t_lo] * 6 + [-INF])
            self._tq_ub = np.array([self.t_hi] * 6 + [INF])
            self._tq_c = np.zeros((1, 6))
            self._tension_qp.setup(np.eye(6), np.zeros(6), self._tq_c, self._tq_lb, self._tq_ub)
        h = self.w_mat.T @ self.w_mat + 1e-9 * np.eye(6)
        g = -(self.w_mat.T @ w_des)
        if self._tension_qp.solve(h, g, self._tq_c, self._tq_lb, self._tq_ub) == STATUS_OK:
            self.tens_des[:] = self._tension_qp.x
        else:
            np.clip(np.linalg.solve(self.w_mat, w_des), self.t_lo, self.t_hi, out=self.tens_des)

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

    def _idle_outputs(self, st: StepStatus) -> None:
        if self._disable_at is not None:
            if self.drives_at_rest or st.t_s >= self._disable_at:
                self.devices.drives.disable()
                self._disable_at = None
        st.step_fraction = 0.0
        st.active = 0
        self.xi[:] = 0.0
        self.xi_prev[:] = 0.0
        self.lspeed_prev[:] = 0.0
        # keep the commanded pose on the estimate so servo-on starts where the platform is
        self.pose_cmd[:] = self.pose_est
        self.pose_ref[:] = self.pose_est
        self.profiles.reset(self.lengths_meas)

    def _output_halt(self) -> None:
        try:
            self.devices.drives.halt_all()
        except Exception:
            pass
        self.halted = True

    # -- modes and faults -----------------------------------------------------------
    def _fault(self, reason: str) -> None:
        self.mode.fault(reason, self.status.t_s)
        self._output_halt()

    def _on_mode_change(self, before: Mode) -> None:
        now = self.mode.mode
        d = self.devices.drives
        if now == before:
            return
        if now in (Mode.RATE, Mode.FORCE, Mode.HOME, Mode.STIFFNESS) and before in (
            Mode.OFF, Mode.FAULT, Mode.STOPPED
        ):
            self.pose_cmd[:] = self.pose_est
            self.pose_ref[:] = self.pose_est
            self.profiles.reset(self.lengths_meas)
            self.xi_prev[:] = 0.0
            self.lspeed_prev[:] = 0.0
            self.tau_int[:] = 0.0
            self.t_int[:] = 0.0
            self._disable_at = None
            d.reset_faults()
            d.enable()
            self.halted = False
        if now == Mode.STIFFNESS:
            self.pose_ref[:] = self.pose_cmd
            d.select_torque_path()
        elif before == Mode.STIFFNESS and now in (Mode.RATE, Mode.FORCE, Mode.HOME):
            # back to set-point control from where the platform is
            self.pose_cmd[:] = self.pose_est
            self.profiles.reset(self.lengths_meas)
            self.xi_prev[:] = 0.0
            self.lspeed_prev[:] = 0.0
        if self.settings.output == "torque" and now in (Mode.RATE, Mode.FORCE, Mode.HOME):
            d.select_torque_path()
        if now in (Mode.OFF, Mode.STOPPED):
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


__all__ = ["INF", "STAGES", "Controller", "Devices", "StepStatus"]
