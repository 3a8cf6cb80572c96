"""The hot path: one control cycle's stages on the controller's state.

:class:`Cycle` owns the state (:class:`~robocrane.control.core.state.StatePack`) and
calls the compiled stages of :mod:`robocrane.control.core` in the order of the flow —
:meth:`~Cycle.sense`, :meth:`~Cycle.estimate`, :meth:`~Cycle.operator_twist`,
:meth:`~Cycle.shape`, :meth:`~Cycle.solve_qp`, :meth:`~Cycle.check`,
:meth:`~Cycle.output_counts` — plus the persistent objects they use (the QP solver,
the twist profile, the clearance model). It knows nothing of modes or devices:
the :class:`~robocrane.control.controller.Controller` reads the devices, decides what
the mode asks for, and calls these in turn. None of them allocates, raises or does I/O.

Each stage that takes only the state is called through its compiled entry point
(:func:`robocrane._jit.entry_point`: no type dispatch per call); the arrays it works
on are named views of the state, set up once here and exposed as attributes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane._jit import entry_point
from robocrane.control.clearance import ClearanceModel
from robocrane.control.core import (
    check,
    decide,
    estimate,
    output,
    qp,
    sense,
    statics,
    supervise,
)
from robocrane.control.core.shape import TwistProfile
from robocrane.control.core.state import StatePack
from robocrane.control.settings import ControllerSettings
from robocrane.control.solvers import STATUS_OK, GoldfarbIdnaniSolver, QPSolver
from robocrane.crane import Crane
from robocrane.devices.interfaces import STOPPING_FAULTS
from robocrane.errors import RobocraneError

FloatArray = NDArray[np.float64]

FK_TOL_M = 1e-10
"""Forward-kinematics tolerance of the estimate [m]."""
FK_MAX_ITERATIONS = 20
"""Newton iterations the estimate may take."""


class Cycle:
    """The stages of the control cycle on one state (see the module docstring).

    Args:
        crane: the validated model (with limits, winches and encoders).
        settings: validated controller settings.
        solver: the persistent QP solver.
        payload_mass, payload_com: the payload the controller checks tensions with.
        payload_half: half sizes of the payload's box for the clearance (None: none).
        force_channel: the force sensor's A/D channel (None: none).
        load_cells: the load cells' A/D channels (six, or none), offset [V] and
            scale [V/N].
        has_analog: an A/D is read.

    Raises:
        RobocraneError: a payload box that is not three positive sizes.
    """

    def __init__(self, crane: Crane, settings: ControllerSettings, solver: QPSolver,
                 payload_mass: float, payload_com: FloatArray, payload_half: FloatArray | None,
                 *, force_channel: int | None, load_cells: tuple[tuple[int, ...], float, float],
                 has_analog: bool) -> None:
        assert crane.limits is not None and crane.encoders is not None
        s = settings
        lim = crane.limits
        self.crane = crane
        self.dt = s.period_s
        self.pack = pk = StatePack()
        v = pk.view
        # -- the model's and the settings' records (constant) ---------------------------
        v("model.base_points", crane.base_points)
        v("model.platform_points", crane.platform_points)
        v("model.gravity", crane.gravity)
        self.masses = v("model.masses", [crane.platform.mass_kg, float(payload_mass)])
        self.coms = v("model.coms", np.vstack([crane.platform.com_m, payload_com]))
        v("model.inertias", np.stack([crane.platform.inertia_kg_m2,
                                      payload_inertia(crane, float(payload_mass))]))
        self.extra = v("model.extra")
        plane_n, plane_d = crane.upper_plane()
        self.plane_n = v("model.plane_n", plane_n)
        self.plane_d = plane_d
        v("model.plane_d", plane_d)
        self.home_lengths = v("model.home_lengths", crane.cable_lengths(crane.home))
        self.cpm = v("model.counts_per_m", crane.encoders.counts_per_m)
        self.bits = crane.encoders.counter_bits
        v("model.counter_bits", self.bits)
        v("model.t_min_n", crane.cables.t_min_n)
        v("model.t_max_n", crane.cables.t_max_n)
        v("model.min_plane_distance_m", crane.safety.min_plane_distance_m)
        v("model.platform_speed_m_s", lim.platform_speed_m_s)
        v("model.platform_angular_speed_rad_s", lim.platform_angular_speed_rad_s)
        if crane.force_sensor is not None:
            v("model.plate", crane.force_sensor.position_m)
        params = pk.record("settings")["qp"]
        for prm in qp.PARAMS:
            params[prm.name] = prm.value(crane, s)
        self.qp_params = params
        self.weights = v("settings.weights", s.qp.tracking)
        fs = crane.force_sensor
        cells, cell_offset_v, cell_scale = load_cells
        sense_settings = pk.record("settings")["sense"]
        for name, value in (
                ("dt_s", self.dt), ("encoder_jump_m", s.encoder_jump_m),
                ("force_range_n", s.force_range_n),
                ("force_channel", -1 if force_channel is None or fs is None else force_channel),
                ("force_offset_v", fs.offset_v if fs else 0.0),
                ("force_scale_v_per_m", fs.scale_v_per_m if fs else 1.0),
                ("force_stiffness_n_m", fs.stiffness_n_m if fs else 0.0),
                ("cell_offset_v", cell_offset_v), ("cell_scale_v_per_n", cell_scale),
                ("n_cells", len(cells)), ("has_analog", int(has_analog)),
                ("stopping_fault_mask", int(STOPPING_FAULTS))):
            sense_settings[name] = value
        sup = pk.record("settings")["sup"]
        for name, value in s.supervision.record_values(crane, self.dt).items():
            sup[name] = value
        sup["n_cells"] = len(cells)
        v("settings.fk_tol_m", FK_TOL_M)
        v("settings.fk_max_residual_m", s.fk_max_residual_m)
        v("settings.fk_max_iterations", FK_MAX_ITERATIONS)
        v("settings.max_halvings", s.max_halvings)
        # -- the stages' data (named views) ----------------------------------------------
        home = crane.home
        self.raw_counts = v("meas.raw_counts")
        self.last_raw = v("meas.last_raw")
        self.counts = v("meas.counts")
        self.cells = v("meas.cells")[: len(cells)]
        self.cells[:] = cells
        self.use_cells = bool(len(cells))
        self.lengths_meas = v("meas.lengths")
        self.lengths_prev = v("meas.lengths_prev")
        self.lspeed_meas = v("meas.lspeed")
        self.analog_buf = v("meas.analog")
        self.t_meas = v("meas.t_meas", np.nan)
        self.axes = v("meas.axes")
        self._max_change = v("meas.max_change")
        self._force_z = v("meas.force_z")
        self._drive_fault = v("meas.drive_fault")
        self.pose_est = v("est.pose", home)
        self.pose_guess = v("est.guess", home)
        self.fk_info = v("est.fk_info")
        self.pose_cmd = v("cmd.pose", home)
        self.tool_pose = v("cmd.tool", np.eye(4))
        self.target = v("cmd.target")
        self.shaped = v("cmd.shaped")
        self.taken = v("cmd.taken")
        self.taken_prev = v("cmd.taken_prev")
        self.xi_des = v("cmd.xi_des")
        self.xi = v("cmd.xi")
        self.xi_prev = v("cmd.xi_prev")
        self.lspeed_cmd = v("cmd.lspeed")
        self.lspeed_prev = v("cmd.lspeed_prev")
        self.laccel_cmd = v("cmd.laccel")
        self.lengths_next = v("cmd.lengths")
        self.w_mat = v("qp.w_mat")
        self.lengths_cmd = v("qp.lengths")
        self.tensions_cmd = v("qp.tensions")
        self.j_t = v("qp.j_t")
        self.clear_grad = v("qp.clear_grad")
        self.clear_d = v("qp.clear_d")
        self._n_clear = v("qp.n_clear")
        v("qp.use_cells", int(self.use_cells))
        self._qp_active = v("qp.active")
        self._d_safe = v("settings.qp.clearance_m")
        self.pose_next = v("check.pose", home)
        self.tensions_next = v("check.tensions")
        self._fraction = v("check.fraction")
        self._margin = v("check.min_margin_n")
        self._limiting = v("check.limiting_cable")
        self._active = v("check.active")
        self.setpoint_counts = v("out.counts")
        self.ws_statics = v("ws.statics")
        self.ws_check = v("ws.check")
        # -- the persistent parts -------------------------------------------------------
        self.qp = qp.TwistQP(solver, pk.record("qp"))
        self.qp_log: list[tuple[FloatArray, ...]] | None = None
        # the compiled in-house solver runs inside the compiled QP stage: its settings
        # and workspaces are the state's
        self._gi = solver if isinstance(solver, GoldfarbIdnaniSolver) else None
        if self._gi is not None:
            v("settings.gi", self._gi.settings)
        self.profile = TwistProfile(crane, self.dt, self.target, self.shaped)
        self.frame = -1
        """The frame the shaped command is in (−1: none yet: the next cycle re-seeds)."""
        self.hand_over_rate: FloatArray | None = None
        self.clearance = ClearanceModel(crane, payload_half, self.coms[1],
                                        every=s.clearance_every, period_s=self.dt)
        self.damper_gain = qp.damper_gain(crane, s)
        self.n_clear = 0
        arr = pk.array
        self._estimate_stage = entry_point(estimate.estimate_stage, arr)
        self._command_stage = entry_point(decide.command_stage, arr, 0.0)
        self._twist_stage = entry_point(decide.twist_stage, arr, 0)
        self._taken_stage = entry_point(decide.taken_stage, arr, 0)
        self._qp_stage = entry_point(qp.qp_stage, arr)
        self._prepare_stage = entry_point(qp.prepare_stage, arr)
        self._check_stage = entry_point(check.check_stage, arr, False)
        self._output_stage = entry_point(output.output_stage, arr)
        self._sense_stage = sense.sense_stage  # (takes the devices' arrays: dispatched)
        self._supervise_stage = supervise.supervise_stage  # (the drives' flags: dispatched)
        self._reset_supervision = entry_point(supervise.reset_supervision, arr)
        self._reset_tracking = entry_point(supervise.reset_tracking, arr)
        self._sup = pk.record("sup")

    # -- the stages, in order ------------------------------------------------------------
    def sense(self, fault_flags: Any, axes: Any) -> int:
        """Sense on ``raw_counts`` and ``analog_buf`` (already read from the devices), the
        drives' fault bits and the operator's axes; returns the ``SENSE_*`` code."""
        return int(self._sense_stage(self.pack.array, fault_flags, axes))

    @property
    def max_change_m(self) -> float:
        """The largest cable-length change of the last sense [m]."""
        return float(self._max_change[0])

    @property
    def force_z_n(self) -> float:
        """The contact force of the last sense [N]."""
        return float(self._force_z[0])

    @property
    def drive_fault(self) -> bool:
        """The last sense saw a stopping drive fault."""
        return bool(self._drive_fault[0])

    def estimate(self) -> bool:
        """Forward kinematics of the measured lengths; whether the estimate was accepted."""
        return bool(self._estimate_stage(self.pack.array))

    def supervise(self, saturated: Any, feedback_seq: Any, setpoint: bool,
                  drives_follow: bool) -> int:
        """The sensors against the model (``saturated``: the drives' torque-at-limit
        flags; ``feedback_seq``: their position-sample counters; ``setpoint``: the
        set-point path is active; ``drives_follow``: the drives' own loops follow the
        set-points); returns the ``SUP_*`` code."""
        return int(self._supervise_stage(self.pack.array, saturated, feedback_seq, setpoint,
                                         drives_follow))

    def supervision_reason(self, code: int) -> str:
        """The fault reason of a failed check."""
        sup = self._sup
        return supervise.describe(code, int(sup["cable"]), float(sup["value_a"]),
                                  float(sup["value_b"]))

    def reset_supervision(self) -> None:
        """Start the checks afresh (servo on)."""
        self._reset_supervision(self.pack.array)

    def operator_command(self, rate: float) -> None:
        """The operator's axes scaled by the rate and the speed limits → ``target``
        (the command in the command frame's coordinates)."""
        self._command_stage(self.pack.array, rate)

    def shape(self, frame: int) -> int:
        """``target`` (a command of ``frame``) shaped — jerk-limited, its direction kept —
        into ``shaped``, and that as the twist at the commanded pose into ``xi_des``;
        returns the profile's ``PROFILE_*`` code. A frame other than the last cycle's
        first re-seeds the profile from the twist last taken."""
        if frame != self.frame:
            self.reseed(frame)
        code = self.profile.advance()
        self._twist_stage(self.pack.array, frame)
        return code

    def reseed(self, frame: int) -> None:
        """The profile restarted from the twist last taken, in ``frame``'s coordinates
        (at rest in that motion's rate)."""
        c = np.empty(6)
        decide.twist_in_frame(self.xi_prev, frame, self.pose_cmd, self.tool_pose, c)
        r = None
        if self.hand_over_rate is not None:
            r = np.empty(6)
            decide.twist_in_frame(self.hand_over_rate, frame, self.pose_cmd, self.tool_pose, r)
            self.hand_over_rate = None
        self.profile.reset(c, r)
        self.taken[:] = c
        self.frame = frame

    def solve_qp(self, d_safe: float, cycle_number: int) -> bool:
        """The clearance rows (``d_safe``: the clearance this cycle [m]), then the QP at
        the commanded pose; whether it was solved (else the twist is zero)."""
        self._d_safe[0] = d_safe
        self.n_clear = n = self.clearance.track(self.pose_cmd, self.xi, cycle_number,
                                                self.clear_grad, self.clear_d, d_safe,
                                                self.damper_gain)
        self._n_clear[0] = n
        if self._gi is not None:
            ok = self._qp_stage(self.pack.array) == qp.QP_OK
        else:
            ok = self._solve_generic()
        if self.qp_log is not None:  # recording for the solver comparison (off by default)
            q = self.qp
            self.qp_log.append((q.h.copy(), q.g.copy(), q.c.copy(), q.lower.copy(),
                                q.upper.copy()))
        return ok

    def _solve_generic(self) -> bool:
        """The QP stage with a solver other than the compiled ``gi``: the compiled
        preparation, then the solver's own call."""
        q = self.qp
        ok = (self._prepare_stage(self.pack.array) == 0 and q.solve() == STATUS_OK)
        if ok:
            self.xi[:] = q.x[:6]
            self._qp_active[0] = q.active_bits()
        else:
            self.xi[:] = 0.0
            self._qp_active[0] = 0
        return ok

    def check(self, qp_ok: bool) -> None:
        """The exact check of the next commanded pose; it becomes the commanded pose and
        its cable lengths the set-points. The profile goes on from the twist taken."""
        self._check_stage(self.pack.array, qp_ok)
        self._taken_stage(self.pack.array, self.frame)
        self.profile.follow(self.taken, self.taken_prev)
        self.xi_prev[:] = self.xi

    @property
    def step_fraction(self) -> float:
        """The share of the QP's step the exact check allowed."""
        return float(self._fraction[0])

    @property
    def min_margin_n(self) -> float:
        """The smallest tension margin at the checked pose [N]."""
        return float(self._margin[0])

    @property
    def limiting_cable(self) -> int:
        """Its cable (0-based)."""
        return int(self._limiting[0])

    @property
    def active_bits(self) -> int:
        """The cycle's status bits (:data:`~robocrane.control.core.qp.STATUS_NAMES`)."""
        return int(self._active[0])

    def output_counts(self) -> None:
        """The set-points (the commanded pose's cable lengths) → ``setpoint_counts``."""
        self._output_stage(self.pack.array)

    # -- helpers of the controller ---------------------------------------------------------
    def hold_here(self, twist: FloatArray | None = None, rate: FloatArray | None = None,
                  lead: FloatArray | None = None) -> None:
        """Start the commanded motion afresh from the estimate (servo on, idle, leaving
        the torque path): the commanded pose at the estimate, moving with ``twist`` (at
        rest when None) and changing at ``rate`` (zero when None), the set-points its
        cable lengths. ``lead`` [m]: the set-points that far ahead of the measured
        lengths instead (a drive's own profile follows a moving set-point that far
        behind: starting it there, the drum keeps its speed); the commanded pose is then
        the pose of those lengths."""
        if lead is None:
            self.pose_cmd[:] = self.pose_est
        else:
            try:
                fk = self.crane.forward_kinematics(self.lengths_meas + lead, self.pose_est)
                self.pose_cmd[:] = fk.pose
            except RobocraneError:
                self.pose_cmd[:] = self.pose_est
        self.lengths_next[:] = self.crane.cable_lengths(self.pose_cmd)
        self.frame = -1  # (the next cycle's shape re-seeds the profile from xi_prev)
        self.hand_over_rate = rate
        if twist is None:
            self.profile.reset()
            self.xi_prev[:] = 0.0
            self.xi[:] = 0.0
        else:
            self.xi_prev[:] = twist
            self.xi[:] = twist
        w = self.crane.structure_matrix(self.pose_cmd)
        self.lspeed_prev[:] = -(w.T @ self.xi_prev)
        self.lspeed_cmd[:] = self.lspeed_prev
        self.laccel_cmd[:] = 0.0
        self._reset_tracking(self.pack.array)  # (the set-points jump here, the drums do not)

    def tension_band(self, pose: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The tensions the QP keeps at ``pose`` with this cycle's loads
        (:func:`tension_band`) [N]."""
        p = self.pack.record("settings")["qp"]
        m = self.pack.record("model")
        return tension_band(self.crane, pose, self.masses, self.coms, np.array(m["inertias"]),
                            float(p["t_lo_n"]), float(p["t_hi_n"]))

    def load_kernels(self, calls: tuple[tuple[Any, tuple[Any, ...]], ...]) -> None:
        """Load (or compile) the given kernels for the given arguments now: numba loads
        each on its first call otherwise, milliseconds inside the cycle that first needs
        it."""
        for fn, args in calls:
            entry_point(fn, *args)


def tension_band(crane: Crane, pose: FloatArray, masses: FloatArray, coms: FloatArray,
                 inertias: FloatArray, t_lo: float | None = None,
                 t_hi: float | None = None) -> tuple[FloatArray, FloatArray]:
    """The tensions the QP keeps at ``pose``, per cable: ``t_lo`` and ``t_hi`` (by default
    ``t_min + margin`` and ``t_max − margin``) narrowed by what accelerating the loads
    (``masses (2,)``, ``coms (2, 3)``, ``inertias (2, 3, 3)``: platform, payload) within
    the platform's acceleration limits may take or add there
    (:func:`~robocrane.control.core.statics.dynamic_tension_bound`) [N]."""
    lo = crane.cables.t_min_n + crane.safety.tension_margin_n if t_lo is None else t_lo
    hi = crane.cables.t_max_n - crane.safety.tension_margin_n if t_hi is None else t_hi
    pose = np.ascontiguousarray(pose, dtype=np.float64)
    ws = np.empty(statics.STATICS_WORKSPACE)
    statics.tension_state(pose, crane.base_points, crane.platform_points, crane.gravity,
                          np.ascontiguousarray(masses, dtype=np.float64),
                          np.ascontiguousarray(coms, dtype=np.float64), np.zeros(6),
                          np.empty((6, 6)), np.empty(6), np.empty(6), np.empty((6, 6)), ws)
    dyn = np.empty(6)
    lim = crane.limits
    assert lim is not None
    statics.dynamic_tension_bound(pose, np.ascontiguousarray(masses, dtype=np.float64),
                                  np.ascontiguousarray(coms, dtype=np.float64),
                                  np.ascontiguousarray(inertias, dtype=np.float64),
                                  lim.platform_accel_m_s2, lim.platform_angular_accel_rad_s2,
                                  ws, np.empty((6, 6)), dyn)
    return lo + dyn, hi - dyn


def carried_band(crane: Crane, pose: FloatArray, payload_mass: float,
                 payload_com: Any = (0.0, 0.0, 0.0)) -> tuple[FloatArray, FloatArray]:
    """:func:`tension_band` for the platform carrying ``payload_mass`` at ``payload_com``
    (in {P}; its inertia :func:`payload_inertia`), as the controller carries it."""
    masses = np.array([crane.platform.mass_kg, payload_mass], dtype=np.float64)
    coms = np.vstack([crane.platform.com_m, np.asarray(payload_com, dtype=np.float64)])
    inertias = np.stack([np.asarray(crane.platform.inertia_kg_m2, dtype=np.float64),
                         payload_inertia(crane, payload_mass)])
    return tension_band(crane, pose, masses, coms, inertias)


def band_problems(tensions: FloatArray, lo: FloatArray, hi: FloatArray) -> list[str]:
    """The cables whose ``tensions`` leave the band ``[lo, hi]`` the controller keeps
    (:func:`tension_band`), the worst one each way, named."""
    out = []
    k = int(np.argmin(tensions - lo))
    if tensions[k] < lo[k]:
        out.append(f"cable {k + 1}'s tension {tensions[k]:.0f} N is below the "
                   f"{lo[k]:.0f} N the controller keeps there")
    k = int(np.argmax(tensions - hi))
    if tensions[k] > hi[k]:
        out.append(f"cable {k + 1}'s tension {tensions[k]:.0f} N is above the "
                   f"{hi[k]:.0f} N the controller keeps there")
    return out


def payload_inertia(crane: Crane, payload_mass: float) -> FloatArray:
    """The payload's inertia about its centre of mass [kg·m²]: the model's, scaled with
    the mass carried (the model's payload shape, heavier or lighter)."""
    p = crane.payload
    if p.mass_kg <= 0.0:
        return np.zeros((3, 3))
    return np.asarray(p.inertia_kg_m2, dtype=np.float64) * (payload_mass / p.mass_kg)


def payload_half_extents(payload_size: Any) -> FloatArray | None:
    """Half sizes of a payload box given by its full sizes (None: no payload geometry).

    Raises:
        RobocraneError: not three positive sizes.
    """
    if payload_size is None:
        return None
    half = np.asarray(payload_size, float) / 2.0
    if half.shape != (3,) or not np.all(half > 0):
        raise RobocraneError(f"payload_size must be 3 positive sizes, got {payload_size}")
    return half


__all__ = ["FK_MAX_ITERATIONS", "FK_TOL_M", "Cycle", "band_problems", "carried_band",
           "payload_half_extents", "payload_inertia", "tension_band"]
