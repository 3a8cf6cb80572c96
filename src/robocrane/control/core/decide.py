"""Decide: the operator's input in the chosen command frame → the desired platform twist
(DESIGN §4, step 3), and the modes' own twists (force admittance, the home move).

The operator's normalised 6-vector ``a ∈ [−1, 1]⁶`` (three translations, then
three rotations, in the selected command frame) is scaled by the rate
parameter cp ∈ [0, 1] (the seed's throttle) and by the model's platform speed
limits, then expressed as the twist ``ξ = (v, ω)`` of the platform origin in
{B} that realises the seed's composition rule for that frame over one cycle:

* ``base`` (``T⁺ = ΔT·T``): ``ω = ω_B``, ``v = u̇_B + ω × p`` — rotation about
  the base origin;
* ``platform`` (``T⁺ = T·ΔT``): ``ω = R·ω_P``, ``v = R·u̇_P``;
* ``tool`` (``T⁺ = T·X·ΔT·X⁻¹``): with the tool point ``q = p + R·x``,
  ``ω = R·R_X·ω_X``, ``v_q = R·R_X·u̇_X`` and ``v = v_q − ω × (R·x)``;
* ``base-aligned`` (base axes through the tool point): ``ω = ω_B``,
  ``v = u̇_B − ω × (R·x)``.

The command ``(u̇, ω)`` of a frame is what the shape stage makes jerk-limited
(:func:`frame_command`, then shaped, then :func:`frame_twist` at the current pose): so
a rotation about a tool point stays a rotation about that point while it builds up
and dies away. Modes whose target is a platform twist itself (the home move, an
automatic procedure) use ``FRAME_TWIST``. :func:`twist_in_frame` is the inverse
(the twist taken, back into the frame's coordinates).

The readable reference is :func:`robocrane.poses.compose_increment` (the frames'
composition rules on poses), which the tests hold :func:`operator_twist` against.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from robocrane._jit import kernel
from robocrane.control.modes import FRAME_BASE, FRAME_PLATFORM, FRAME_TOOL, FRAME_TWIST
from robocrane.poses import log_so3

FloatArray = NDArray[np.float64]


@kernel(error_model="python", inline="always")
def _tool_rot_dot(pose, tool, i, x0, x1, x2):  # pragma: no cover - compiled
    """Row ``i`` of ``R_BX = R·R_X`` (pose's rotation times the tool's) dotted with ``x``."""
    acc = 0.0
    acc += (pose[i, 0] * tool[0, 0] + pose[i, 1] * tool[1, 0] + pose[i, 2] * tool[2, 0]) * x0
    acc += (pose[i, 0] * tool[0, 1] + pose[i, 1] * tool[1, 1] + pose[i, 2] * tool[2, 1]) * x1
    acc += (pose[i, 0] * tool[0, 2] + pose[i, 1] * tool[1, 2] + pose[i, 2] * tool[2, 2]) * x2
    return acc


@kernel(error_model="python")
def frame_command(axes, rate, v_max, w_max, out):  # pragma: no cover - compiled
    """The operator's ``axes`` (each clipped to [−1, 1]) scaled by the rate and the speed
    limits: the command ``(u̇, ω)`` in the command frame's coordinates [m/s, rad/s]."""
    for i in range(3):
        out[i] = min(1.0, max(-1.0, axes[i])) * rate * v_max
        out[3 + i] = min(1.0, max(-1.0, axes[3 + i])) * rate * w_max


@kernel(error_model="python")
def frame_twist(c, frame, pose, tool, out):  # pragma: no cover - compiled
    """The base-frame twist ``out (6,)`` that realises the command ``c = (u̇, ω)`` of the
    command ``frame`` at ``pose`` (module docstring; ``FRAME_TWIST``: ``c`` is the twist
    itself). ``out`` may be ``c``."""
    ud0, ud1, ud2, wd0, wd1, wd2 = c[0], c[1], c[2], c[3], c[4], c[5]
    if frame == FRAME_TWIST:
        for i in range(6):
            out[i] = c[i]
        return
    if frame == FRAME_BASE:
        px = pose[0, 3]
        py = pose[1, 3]
        pz = pose[2, 3]
        out[3] = wd0
        out[4] = wd1
        out[5] = wd2
        out[0] = ud0 + wd1 * pz - wd2 * py
        out[1] = ud1 + wd2 * px - wd0 * pz
        out[2] = ud2 + wd0 * py - wd1 * px
        return
    if frame == FRAME_PLATFORM:
        for i in range(3):
            out[i] = pose[i, 0] * ud0 + pose[i, 1] * ud1 + pose[i, 2] * ud2
            out[3 + i] = pose[i, 0] * wd0 + pose[i, 1] * wd1 + pose[i, 2] * wd2
        return
    # tool point offset in base coordinates: R·x
    rx0 = pose[0, 0] * tool[0, 3] + pose[0, 1] * tool[1, 3] + pose[0, 2] * tool[2, 3]
    rx1 = pose[1, 0] * tool[0, 3] + pose[1, 1] * tool[1, 3] + pose[1, 2] * tool[2, 3]
    rx2 = pose[2, 0] * tool[0, 3] + pose[2, 1] * tool[1, 3] + pose[2, 2] * tool[2, 3]
    if frame == FRAME_TOOL:  # the operator's axes are the tool's: rotate by R_BX = R·R_X
        vq0 = _tool_rot_dot(pose, tool, 0, ud0, ud1, ud2)
        vq1 = _tool_rot_dot(pose, tool, 1, ud0, ud1, ud2)
        vq2 = _tool_rot_dot(pose, tool, 2, ud0, ud1, ud2)
        w0 = _tool_rot_dot(pose, tool, 0, wd0, wd1, wd2)
        w1 = _tool_rot_dot(pose, tool, 1, wd0, wd1, wd2)
        w2 = _tool_rot_dot(pose, tool, 2, wd0, wd1, wd2)
    else:
        vq0, vq1, vq2 = ud0, ud1, ud2
        w0, w1, w2 = wd0, wd1, wd2
    out[3] = w0
    out[4] = w1
    out[5] = w2
    out[0] = vq0 - (w1 * rx2 - w2 * rx1)
    out[1] = vq1 - (w2 * rx0 - w0 * rx2)
    out[2] = vq2 - (w0 * rx1 - w1 * rx0)


@kernel(error_model="python", inline="always")
def _tool_rot_t_dot(pose, tool, j, x0, x1, x2):  # pragma: no cover - compiled
    """Column ``j`` of ``R_BX = R·R_X`` dotted with ``x`` (``(R_BXᵀ x)_j``)."""
    acc = 0.0
    for i in range(3):
        r = pose[i, 0] * tool[0, j] + pose[i, 1] * tool[1, j] + pose[i, 2] * tool[2, j]
        acc += r * (x0 if i == 0 else (x1 if i == 1 else x2))
    return acc


@kernel(error_model="python")
def twist_in_frame(xi, frame, pose, tool, out):  # pragma: no cover - compiled
    """The command ``out = (u̇, ω)`` of ``frame`` whose twist (:func:`frame_twist`) is
    ``xi``: its inverse. ``out`` may be ``xi``."""
    v0, v1, v2, w0, w1, w2 = xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]
    if frame == FRAME_TWIST:
        for i in range(6):
            out[i] = xi[i]
        return
    if frame == FRAME_BASE:  # v = u̇ + ω × p
        px = pose[0, 3]
        py = pose[1, 3]
        pz = pose[2, 3]
        out[0] = v0 - (w1 * pz - w2 * py)
        out[1] = v1 - (w2 * px - w0 * pz)
        out[2] = v2 - (w0 * py - w1 * px)
        out[3] = w0
        out[4] = w1
        out[5] = w2
        return
    if frame == FRAME_PLATFORM:  # v = R u̇, ω = R ω_P
        for j in range(3):
            a = pose[0, j] * v0 + pose[1, j] * v1 + pose[2, j] * v2
            b = pose[0, j] * w0 + pose[1, j] * w1 + pose[2, j] * w2
            out[j] = a
            out[3 + j] = b
        return
    rx0 = pose[0, 0] * tool[0, 3] + pose[0, 1] * tool[1, 3] + pose[0, 2] * tool[2, 3]
    rx1 = pose[1, 0] * tool[0, 3] + pose[1, 1] * tool[1, 3] + pose[1, 2] * tool[2, 3]
    rx2 = pose[2, 0] * tool[0, 3] + pose[2, 1] * tool[1, 3] + pose[2, 2] * tool[2, 3]
    # the tool point's velocity v_q = v + ω × (R x)
    q0 = v0 + (w1 * rx2 - w2 * rx1)
    q1 = v1 + (w2 * rx0 - w0 * rx2)
    q2 = v2 + (w0 * rx1 - w1 * rx0)
    if frame == FRAME_TOOL:
        a0 = _tool_rot_t_dot(pose, tool, 0, q0, q1, q2)
        a1 = _tool_rot_t_dot(pose, tool, 1, q0, q1, q2)
        a2 = _tool_rot_t_dot(pose, tool, 2, q0, q1, q2)
        b0 = _tool_rot_t_dot(pose, tool, 0, w0, w1, w2)
        b1 = _tool_rot_t_dot(pose, tool, 1, w0, w1, w2)
        b2 = _tool_rot_t_dot(pose, tool, 2, w0, w1, w2)
        out[0], out[1], out[2], out[3], out[4], out[5] = a0, a1, a2, b0, b1, b2
        return
    out[0], out[1], out[2], out[3], out[4], out[5] = q0, q1, q2, w0, w1, w2


@kernel(error_model="python")
def operator_twist(axes, rate, v_max, w_max, frame, pose, tool, out):  # pragma: no cover
    """Fill ``out (6,)`` with the base-frame twist for operator ``axes`` (module docstring):
    :func:`frame_command`, then :func:`frame_twist`.

    Args:
        axes: (6,) normalised input, each in [−1, 1] (clipped here).
        rate: throttle cp in [0, 1].
        v_max, w_max: full-scale linear [m/s] and angular [rad/s] speeds.
        frame: one of the ``FRAME_*`` codes.
        pose: (4, 4) current commanded pose T_BP.
        tool: (4, 4) tool frame X = T_PX (ignored for base/platform).
    """
    frame_command(axes, rate, v_max, w_max, out)
    frame_twist(out, frame, pose, tool, out)


@kernel(error_model="python")
def command_stage(state, rate):  # pragma: no cover - compiled
    """:func:`frame_command` of the measured axes into ``cmd.target``."""
    s = state[0]
    frame_command(s.meas.axes, rate, s.model.platform_speed_m_s,
                  s.model.platform_angular_speed_rad_s, s.cmd.target)


@kernel(error_model="python")
def twist_stage(state, frame):  # pragma: no cover - compiled
    """:func:`frame_twist` of the shaped command ``cmd.shaped`` at the commanded pose
    into ``cmd.xi_des`` (what the QP tracks)."""
    s = state[0]
    frame_twist(s.cmd.shaped, frame, s.cmd.pose, s.cmd.tool, s.cmd.xi_des)


@kernel(error_model="python")
def taken_stage(state, frame):  # pragma: no cover - compiled
    """The twist taken this cycle (``cmd.xi``) as a command of ``frame`` at the pose it
    started from, into ``cmd.taken`` (the previous one into ``cmd.taken_prev``)."""
    s = state[0]
    for i in range(6):
        s.cmd.taken_prev[i] = s.cmd.taken[i]
    twist_in_frame(s.cmd.xi, frame, s.cmd.start, s.cmd.tool, s.cmd.taken)


class ForceLaw:
    """Force mode along platform Z: a guarded approach, then admittance.

    Until the contact force reaches ``contact_n`` the platform approaches along platform Z
    at ``rate·approach_speed`` (the rate, cp, sets how fast; at zero it stands still).
    Then an admittance with integral action regulates the force to the set-point:
    ``v = gain·e + (gain/τ_i)·∫e`` with ``e = F_set − F``, at most ``speed_max`` either
    way (in contact it holds the force whatever the rate). Contact is lost (back to the
    approach) when the force stays below half of ``contact_n`` for ``lost_s``. The operator
    keeps the other five axes: the law replaces the component of the twist along
    platform Z. That component changes by at most ``accel_m_s2·dt`` a cycle, from the
    platform's own speed along Z when force mode is entered (:meth:`reset`): the law's
    speed is not shaped like the operator's twist, and a step in it (a platform handed
    over descending at 29 mm/s, the approach asking 7 mm/s up) was a jolt that took a
    cable below t_min.

    Args:
        gain_m_s_per_n: the admittance's proportional gain [m/s per N].
        integral_s: its integral time τ_i [s].
        approach_speed_m_s: the guarded approach's speed at rate 1 [m/s].
        speed_max_m_s: the fastest the law moves along platform Z [m/s].
        dt: control period [s].
        accel_m_s2: the fastest its speed changes (the platform's acceleration limit)
            [m/s²].
    """

    def __init__(self, gain_m_s_per_n: float, integral_s: float, approach_speed_m_s: float,
                 speed_max_m_s: float, dt: float, lost_s: float = 0.05,
                 accel_m_s2: float = math.inf) -> None:
        self.gain = gain_m_s_per_n
        self.integral_s = integral_s
        self.approach = approach_speed_m_s
        self.speed_max = speed_max_m_s
        self.dt = dt
        self.lost_cycles = max(1, round(lost_s / dt))
        self.step = accel_m_s2 * dt
        self.reset()

    def reset(self, speed_m_s: float = 0.0) -> None:
        """Start with the approach (entering force mode), from the platform moving along
        its Z at ``speed_m_s``."""
        self.in_contact = False
        self.integral_m = 0.0
        self._low = 0
        self.last_m_s = speed_m_s

    def speed(self, force_z_n: float, setpoint_n: float, rate: float, contact_n: float) -> float:
        """This cycle's speed along platform Z (positive presses) [m/s]."""
        v = self._law(force_z_n, setpoint_n, rate, contact_n)
        last = self.last_m_s
        self.last_m_s = v = max(last - self.step, min(last + self.step, v))
        return v

    def _law(self, force_z_n: float, setpoint_n: float, rate: float, contact_n: float) -> float:
        approach = max(0.0, min(1.0, rate)) * self.approach
        if not self.in_contact:
            if force_z_n >= contact_n:
                self.in_contact = True
                self.integral_m = 0.0
            else:
                return approach
        if force_z_n < 0.5 * contact_n:
            self._low += 1
            if self._low >= self.lost_cycles:
                self.reset()
                return approach
        else:
            self._low = 0
        e = setpoint_n - force_z_n
        v = self.gain * e + self.integral_m
        v_lim = max(-self.speed_max, min(self.speed_max, v))
        # integrate only while not pushing further into a limit (anti-windup)
        if v == v_lim or (v > v_lim) != (e > 0.0):
            self.integral_m += self.gain / self.integral_s * e * self.dt
        return v_lim


def along_platform_z(xi: FloatArray, rot: FloatArray, speed: float) -> None:
    """Replace the component of the twist ``xi``'s velocity along platform Z
    (``rot[:, 2]``) by ``speed``."""
    z = rot[:, 2]
    along = float(xi[:3] @ z)
    xi[:3] += (speed - along) * z


def target_twist(out: FloatArray, pose: FloatArray, target: FloatArray, rate: float,
                 gain_1_s: float, v_max: float, w_max: float, tol: float = 1e-3) -> bool:
    """The move to a target pose (home, go-to): a proportional twist towards ``target``
    capped by the rate-scaled speed limits (the rate at least 0.2), into ``out``; returns
    True (and zero twist) once within ``tol`` [m, rad]."""
    err_p = target[:3, 3] - pose[:3, 3]
    err_r = log_so3(target[:3, :3] @ pose[:3, :3].T)
    dp = float(np.linalg.norm(err_p))
    dr = float(np.linalg.norm(err_r))
    if dp < tol and dr < tol:
        out[:] = 0.0
        return True
    rate = max(rate, 0.2)
    v = min(gain_1_s * dp, rate * v_max)
    w = min(gain_1_s * dr, rate * w_max)
    out[:3] = err_p * (v / dp) if dp > 0 else 0.0
    out[3:] = err_r * (w / dr) if dr > 0 else 0.0
    return False


def translation_only(axes: FloatArray, axis: int, threshold: float = 0.05) -> int:
    """Translate-one-axis: zero the rotations and every translation but the locked axis
    (``axis < 0``: lock the dominant one once it exceeds ``threshold``); returns the
    locked axis (−1 while none)."""
    axes[3:] = 0.0
    if axis < 0:
        k = int(np.argmax(np.abs(axes[:3])))
        if abs(axes[k]) > threshold:
            axis = k
    for i in range(3):
        if i != axis:
            axes[i] = 0.0
    return axis


__all__ = ["ForceLaw", "along_platform_z", "frame_command", "frame_twist", "operator_twist",
           "target_twist", "translation_only", "twist_in_frame"]
