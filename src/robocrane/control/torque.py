"""The torque (D/A) paths: gravity-friction compensation (the seed's Tcomp), the torque
output of the set-point modes, and the stiffness mode (the seed's unimplemented
Stiffness process).

Motor torque per winch (positive hauls cable in, as
:mod:`robocrane.devices.interfaces` defines it)::

    τ_i = (r_i / N_i)·t_i + τ_c,i·σ(ω_i) + b_i·ω_i + J_i·ω̇_i,    ω_i = −N_i·L̇_i / r_i

with t_i the tension the cable must carry, ω_i the haul-in motor speed and ``σ`` a
smoothed sign (``tanh(ω/ω_ε)``) so that the Coulomb term does not chatter at rest
(:func:`compensation_torques`).

* **Torque output** (``output = "torque"`` in the set-point modes): Tcomp at the
  commanded pose plus a cable-space PD (and optional integral) on the
  set-points, and with load cells a PI on the measured tensions
  (:meth:`TorquePaths.setpoint_torques`).
* **Stiffness mode**: a Cartesian spring-damper about a reference pose that the
  operator moves, realised by the tensions of a bounded tension QP
  ``min ‖W t − w_des‖²`` with ``t_min + margin ≤ t ≤ t_max − margin``
  (:meth:`TorquePaths.stiffness`).

These run only in those modes; they allocate a few numpy temporaries per cycle.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from numpy.typing import NDArray

from robocrane.control.core import check, statics
from robocrane.control.solvers import INF, STATUS_OK, DaqpSolver
from robocrane.poses import exp_so3, log_so3

if TYPE_CHECKING:
    from robocrane.control.cycle import Cycle
    from robocrane.control.settings import ControllerSettings

FloatArray = NDArray[np.float64]

OMEGA_EPS_RAD_S = 0.5
"""Speed below which the Coulomb term is smoothed (motor shaft) [rad/s]."""
TENSION_KP = 0.5
"""Proportional gain of the load-cell tension loop (torque paths) [N/N]."""
TENSION_KI_1_S = 20.0
"""Integral gain of the load-cell tension loop [1/s]."""
TENSION_INT_LIMIT_N = 500.0
"""Anti-windup bound of the tension loop's integrator [N]."""
SPRING_PULL_SHARE = 0.25
"""The stiffness mode's spring pulls with at most this share of the suspended weight,
and twists with at most that force's moment at the platform's radius: its anchor (the
reference pose the operator moves) never leads the platform by more than that
deflection. An anchor the cables cannot follow — moved to where the tension band does
not reach, or faster than the platform goes — then waits for the platform instead of
winding the spring up: a wound-up spring asks for a wrench the bounded tensions cannot
give, and what they give instead turned and threw a light platform (its cables went
slack)."""
TWIST_FILTER_S = 0.02
"""Time constant of the stiffness mode's filtered twist estimate [s] (the measured
cable speeds are finite differences of encoder counts: 1 count per cycle is 23 mm/s)."""


@njit(cache=True)
def compensation_torques(tensions, lspeed, laccel, radius, ratio, inertia, coulomb, viscous,
                         omega_eps, limit, out):  # pragma: no cover - compiled
    """Fill ``out (6,)`` with Tcomp for cable tensions, speeds and accelerations, saturated."""
    for i in range(6):
        k = ratio[i] / radius[i]
        w = -k * lspeed[i]
        wd = -k * laccel[i]
        tau = tensions[i] / k + coulomb[i] * math.tanh(w / omega_eps) + viscous[i] * w
        tau += inertia[i] * wd
        if tau > limit[i]:
            tau = limit[i]
        elif tau < -limit[i]:
            tau = -limit[i]
        out[i] = tau


class TorquePaths:
    """The torque paths on a :class:`~robocrane.control.cycle.Cycle`'s state.

    Args:
        cycle: the control cycle (its views: poses, lengths, speeds, W, tensions).
        settings: the controller settings (read at every call: the friction experiment
            swaps them).
        payload_mass: the payload the controller is told of [kg].

    Attributes:
        coulomb, viscous: the friction the compensation uses (the hardware profile's
            calibration, else the model's) [N·m, N·m·s].
        torques: the last torques written [N·m].
        tens_des: the last cable tensions asked for [N].
        pose_ref: the stiffness mode's reference pose.
    """

    def __init__(self, cycle: Cycle, settings: ControllerSettings, payload_mass: float) -> None:
        crane = cycle.crane
        w = crane.winches
        assert w is not None
        self.c = cycle
        self.payload_mass = float(payload_mass)
        self.radius = np.array(w.drum_radius_m)
        self.ratio = np.array(w.gear_ratio)
        self.inertia = np.array(w.inertia_kg_m2)
        self.limit = np.array(w.torque_limit_nm)
        self.coulomb = np.array(settings.friction_coulomb_nm or w.coulomb_friction_nm,
                                dtype=np.float64)
        self.viscous = np.array(settings.friction_viscous_nm_s or w.viscous_friction_nm_s,
                                dtype=np.float64)
        self.t_lo = crane.cables.t_min_n + crane.safety.tension_margin_n
        self.t_hi = crane.cables.t_max_n - crane.safety.tension_margin_n
        self.platform_radius = float(np.linalg.norm(crane.platform_points, axis=1).mean())
        self.torques = np.zeros(6)
        self.tens_des = np.zeros(6)
        self.e6 = np.zeros(6)
        self.tau_int = np.zeros(6)
        self.t_int = np.zeros(6)
        self.twist_est = np.zeros(6)
        self.twist_filtered = np.zeros(6)
        """The twist estimate low-passed over :data:`TWIST_FILTER_S` (the hand-over to
        set-point control starts from it)."""
        self._alpha = cycle.dt / (TWIST_FILTER_S + cycle.dt)
        self.rate_filtered = np.zeros(6)
        self._twist_prev = np.zeros(6)
        self.pose_ref = np.array(crane.home)
        self._zero6 = np.zeros(6)
        self.anchor_xi = np.zeros(6)
        """The anchor's twist this cycle (:meth:`_anchor_twist`)."""
        self._clear_grad = np.zeros_like(cycle.clear_grad)
        self._clear_d = np.zeros_like(cycle.clear_d)
        self._tension_qp: DaqpSolver | None = None
        self._tq_lb = self._tq_ub = self._tq_c = np.zeros(0)

    def kernel_calls(self) -> tuple[tuple[object, tuple[object, ...]], ...]:
        """The kernels these paths call with the arguments they pass (to load them
        when the controller is built, not in the cycle that first takes the path)."""
        c = self.c
        cr = c.crane
        return (
            (statics.tension_state, (
                c.pose_cmd, cr.base_points, cr.platform_points, cr.gravity, c.masses, c.coms,
                c.extra, c.w_mat, c.lengths_cmd, self.tens_des, c.j_t, c.ws_statics)),
            (check.check_step, (
                self.pose_ref, c.xi_des, c.dt, cr.base_points, cr.platform_points, cr.gravity,
                c.masses, c.coms, c.extra, cr.cables.t_min_n, cr.cables.t_max_n, c.plane_n,
                c.plane_d, cr.safety.min_plane_distance_m, 8, c.pose_next, c.tensions_next,
                c.ws_check)),
            (compensation_torques, (
                self.tens_des, c.lspeed_meas, c.lspeed_cmd, self.radius, self.ratio,
                self.inertia, self.coulomb, self.viscous, OMEGA_EPS_RAD_S, self.limit,
                self.torques)),
        )

    def reset(self) -> None:
        """Servo on: the integrators empty, the reference at the commanded pose, at rest."""
        self.tau_int[:] = 0.0
        self.t_int[:] = 0.0
        self.twist_filtered[:] = 0.0
        self.rate_filtered[:] = 0.0
        self._twist_prev[:] = 0.0
        self.pose_ref[:] = self.c.pose_cmd

    # -- the set-point modes' torque output --------------------------------------------
    def setpoint_torques(self, settings: ControllerSettings, l_sp: FloatArray,
                         v_sp: FloatArray, a_sp: FloatArray) -> FloatArray:
        """Tcomp at the commanded pose plus a cable-space PD on the set-points
        (``l_sp, v_sp, a_sp``: lengths, speeds, accelerations); returns the torques."""
        c = self.c
        cr = c.crane
        statics.tension_state(c.pose_cmd, cr.base_points, cr.platform_points, cr.gravity,
                              c.masses, c.coms, c.extra, c.w_mat, c.lengths_cmd,
                              self.tens_des, c.j_t, c.ws_statics)
        # PD in cable space: a longer cable than the set-point needs more haul-in tension;
        # gains from the bandwidth on a sixth of the suspended mass per cable
        m_cable = cr.total_mass(self.payload_mass) / 6.0
        wn = 2.0 * math.pi * settings.torque_bandwidth_hz
        k_p = m_cable * wn * wn
        d_p = 2.0 * settings.torque_damping_ratio * m_cable * wn
        err = self.e6
        np.subtract(c.lengths_meas, l_sp, out=err)
        ki = settings.torque_integral_1_s
        if ki > 0.0:
            self.tau_int += (ki * c.dt) * err
        self.tens_des += k_p * (err + self.tau_int) + d_p * (c.lspeed_meas - v_sp)
        self._tension_loop()
        compensation_torques(self.tens_des, v_sp, a_sp, self.radius, self.ratio,
                             self.inertia, self.coulomb, self.viscous, OMEGA_EPS_RAD_S,
                             self.limit, self.torques)
        return self.torques

    def _tension_loop(self, lo: float = -INF, hi: float = INF) -> None:
        """With load cells: PI on the measured tensions so that winch friction (stiction)
        does not stand between the commanded and the real cable tension. The output is
        to be clipped to ``[lo, hi]``: a cable whose output is there already does not
        integrate further past it (anti-windup: a stiffness cable held at the band's
        lower edge while friction kept it above had wound its integrator to −438 N, and
        when its tension then fell the loop could not raise the torque for a second; the
        cable went to 7 N)."""
        c = self.c
        if not len(c.cells):
            return
        err = self.e6
        np.subtract(self.tens_des, c.t_meas, out=err)
        k_i = TENSION_KI_1_S * c.dt
        for i in range(6):
            out = self.tens_des[i] + TENSION_KP * err[i] + self.t_int[i]
            if not ((out <= lo and err[i] < 0.0) or (out >= hi and err[i] > 0.0)):
                self.t_int[i] += k_i * err[i]
        np.clip(self.t_int, -TENSION_INT_LIMIT_N, TENSION_INT_LIMIT_N, out=self.t_int)
        self.tens_des += TENSION_KP * err
        self.tens_des += self.t_int

    # -- the stiffness mode -------------------------------------------------------------
    def stiffness(self, settings: ControllerSettings, kt: float,
                  kr: float) -> tuple[FloatArray, float, int]:
        """One cycle of the Cartesian spring-damper (``kt`` [N/m], ``kr`` [N·m/rad]) about
        the reference pose (moved by the operator's twist in ``xi_des``); returns
        ``(torques, smallest margin above t_min [N], its cable)``."""
        c = self.c
        cr = c.crane
        s = settings
        dt = c.dt
        # the operator moves the reference (rate control of the spring's anchor)
        check.check_step(self.pose_ref, self._anchor_twist(s.clearance_m), dt, cr.base_points,
                         cr.platform_points, cr.gravity, c.masses, c.coms, c.extra,
                         cr.cables.t_min_n, cr.cables.t_max_n, c.plane_n, c.plane_d,
                         cr.safety.min_plane_distance_m, s.max_halvings, c.pose_next,
                         c.tensions_next, c.ws_check)
        self.pose_ref[:] = c.pose_next
        self._limit_lead(kt, kr)
        # twist estimate from the measured cable speeds: ξ = −W⁻ᵀ L̇
        statics.tension_state(c.pose_est, cr.base_points, cr.platform_points, cr.gravity,
                              c.masses, c.coms, c.extra, c.w_mat, c.lengths_cmd,
                              c.tensions_cmd, c.j_t, c.ws_statics)
        try:
            self.twist_est[:] = np.linalg.solve(c.w_mat.T, -c.lspeed_meas)
        except np.linalg.LinAlgError:
            self.twist_est[:] = 0.0
        self.twist_filtered += self._alpha * (self.twist_est - self.twist_filtered)
        self.rate_filtered += self._alpha * ((self.twist_filtered - self._twist_prev) / dt
                                             - self.rate_filtered)
        self._twist_prev[:] = self.twist_filtered
        e_p = self.pose_ref[:3, 3] - c.pose_est[:3, 3]
        e_r = log_so3(self.pose_ref[:3, :3] @ c.pose_est[:3, :3].T)
        m = cr.total_mass(self.payload_mass)
        dtr = 2.0 * s.damping_ratio * math.sqrt(kt * m)
        drr = 2.0 * s.damping_ratio * math.sqrt(kr * max(m, 1.0))
        w_ctrl = np.concatenate([kt * e_p - dtr * self.twist_est[:3],
                                 kr * e_r - drr * self.twist_est[3:]])
        # cables must supply W t = −w_gravity + w_ctrl
        w_des = w_ctrl + c.w_mat @ c.tensions_cmd  # tensions_cmd balance gravity
        self._solve_tensions(w_des)
        m_lo = self.tens_des - cr.cables.t_min_n
        self._tension_loop(self.t_lo, self.t_hi)
        np.clip(self.tens_des, self.t_lo, self.t_hi, out=self.tens_des)
        c.lspeed_cmd[:] = 0.0
        compensation_torques(self.tens_des, c.lspeed_meas, c.lspeed_cmd, self.radius,
                             self.ratio, self.inertia, self.coulomb, self.viscous,
                             OMEGA_EPS_RAD_S, self.limit, self.torques)
        k = int(np.argmin(m_lo))
        return self.torques, float(m_lo[k]), k

    def _anchor_twist(self, d_safe: float) -> FloatArray:
        """The operator's twist ``xi_des`` for the anchor, scaled down whole (its
        direction kept) to the platform's and the cables' speed limits, as the QP's
        bounds keep the set-point modes: a base-frame rotation turns about the base
        origin, and at 0.06 rad/s four metres below it moves the platform origin at
        0.2 m/s; the platform followed its anchor that fast, and the set-point mode it
        was handed over to could not brake the drives within their own profile limits.

        Then scaled down to the obstacle clearance ``d_safe`` [m] as the QP's velocity
        dampers keep it: a close pair's distance at the anchor may close by at most the
        damper gain's share of its distance to ``d_safe`` a cycle (none once within
        it). The anchor was moved by the tensions' and the plane's check alone, and an
        operator pushing towards the crate took it, and the platform after it, 20 mm
        into the 50 mm clearance."""
        c = self.c
        lim = c.crane.limits
        assert lim is not None  # (validated by the controller)
        xi = self.anchor_xi
        xi[:] = c.xi_des
        scale = 1.0
        v = float(np.abs(xi[:3]).max())
        w = float(np.abs(xi[3:]).max())
        ls = float(np.abs(c.w_mat.T @ xi).max())  # (W at the last estimate)
        for speed, limit in ((v, lim.platform_speed_m_s),
                             (w, lim.platform_angular_speed_rad_s),
                             (ls, lim.cable_speed_m_s)):
            if speed * scale > limit:
                scale = limit / speed
        c_grad, c_d = self._clear_grad, self._clear_d
        n = c.clearance.close_pairs(self.pose_ref, c_grad, c_d)
        gain = c.damper_gain
        for p in range(n):
            rate = float(c_grad[p] @ xi) * scale  # (the distance's rate [m/s])
            allowed = gain * max(float(c_d[p]) - d_safe, 0.0) / c.dt
            if -rate > allowed:
                scale *= allowed / -rate
        if scale < 1.0:
            xi *= scale
        return xi

    def _limit_lead(self, kt: float, kr: float) -> None:
        """The anchor back to within the spring's largest deflection of the estimate
        (:data:`SPRING_PULL_SHARE`)."""
        c = self.c
        cr = c.crane
        ref, est = self.pose_ref, c.pose_est
        pull = SPRING_PULL_SHARE * cr.total_mass(self.payload_mass) * float(
            np.linalg.norm(cr.gravity))
        lead = ref[:3, 3] - est[:3, 3]
        d = float(np.linalg.norm(lead))
        d_max = pull / kt
        if d > d_max:
            ref[:3, 3] = est[:3, 3] + lead * (d_max / d)
        turn = log_so3(ref[:3, :3] @ est[:3, :3].T)
        a = float(np.linalg.norm(turn))
        a_max = pull * self.platform_radius / kr
        if a > a_max:
            ref[:3, :3] = exp_so3(turn * (a_max / a)) @ est[:3, :3]

    def _solve_tensions(self, w_des: FloatArray) -> None:
        """``min ‖W t − w_des‖²`` with ``t_min + margin ≤ t ≤ t_max − margin`` (a small QP)."""
        c = self.c
        if self._tension_qp is None:
            # bounds only; one free dummy row because DAQP's update needs a non-empty A
            self._tension_qp = DaqpSolver()
            self._tq_lb = np.array([self.t_lo] * 6 + [-INF])
            self._tq_ub = np.array([self.t_hi] * 6 + [INF])
            self._tq_c = np.zeros((1, 6))
            self._tension_qp.setup(np.eye(6), np.zeros(6), self._tq_c, self._tq_lb, self._tq_ub)
        h = c.w_mat.T @ c.w_mat + 1e-9 * np.eye(6)
        g = -(c.w_mat.T @ w_des)
        if self._tension_qp.solve(h, g, self._tq_c, self._tq_lb, self._tq_ub) == STATUS_OK:
            self.tens_des[:] = self._tension_qp.x
        else:
            np.clip(np.linalg.solve(c.w_mat, w_des), self.t_lo, self.t_hi, out=self.tens_des)


__all__ = ["OMEGA_EPS_RAD_S", "TorquePaths", "compensation_torques"]
