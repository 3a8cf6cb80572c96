"""The per-physics-step inner loop: cables, winches, encoders, servo boards (numba).

One call of :func:`substep` sits between MuJoCo's ``mj_step1`` (kinematics,
collisions) and ``mj_step2`` (forces → accelerations → Euler integration). It
handles the six winches in compiled code; :func:`run_native` runs whole
batches of physics steps without returning to Python by calling MuJoCo's C
entry points by address (see :mod:`robocrane._cabi`, which also has the fallback).

**Two rates.** The rigid body and contact (MuJoCo) advance by the physics step
(default 1 ms); the servo boards, winches, drums and encoders by the board
step ``dt`` (default 1/3 ms, the seed's ~340 µs boards), ``nsub`` of them per
physics step. Within a physics step board step ``k`` sees cable ``i`` at
``L + k·dt·L̇`` (the platform moving on at the speed it had at the start) and
the platform gets the mean tension of the ``nsub`` board steps. The
platform's fastest modes are far below the physics rate (at 1 ms, ω·Δt is
0.14 for nist-large, 0.29 for nist-mobile; the semi-implicit Euler step is
stable up to 2 and the plant refuses more than 0.5), while the drum–cable–servo
loop keeps the board rate. MuJoCo's step is most of the plant's cost, so this
keeps the boards' fidelity at a third of the cost.

Per winch ``i`` and board step ``dt`` (all SI; motor angle ``θ`` positive paying out):

* **cable geometry** from the free body's state (``qpos = (p, q)``,
  ``qvel = (v, ω_P)`` with ``v`` the platform origin's velocity in {B} and
  ``ω_P`` the angular velocity in {P}), DESIGN §3::

      r = R·b,  ℓ = a − (p + r),  L = |ℓ|,  u = ℓ/L,  L̇ = −u·(v + (R·ω_P) × r)

  This is what MuJoCo's spatial tendons between the same sites compute
  (``ten_length``, ``ten_velocity``; the tests check it), at a quarter of
  the cost of a physics step less;
* **cable** (tension-only, elastic, damped on the stretch rate)::

      λ = λ₀ + (r/N)·θ                        unstretched length
      t = max(0, EA·(L − λ)/λ + c·(L̇ − λ̇))    if L > λ, else 0

  and the platform gets the generalised force of ``Σ t·u`` at the attachment
  points, ``qfrc_applied = (f, Rᵀ·m)`` (``= −Jᵀ·t`` with the tendon Jacobian
  J), plus the external wrench;
* **encoder** on the cable roller at the exit point: it counts the stretched
  cable passing it, ``s += (1 + t/EA)·Δλ``, quantised
  ``count = offset + round(counts_per_m·s)`` (a stuck roller freezes it);
* **servo board** (every board step; modes as :class:`~robocrane.devices.interfaces.DriveMode`):
  a trapezoidal profile generator for the reference ``x_r`` (position mode:
  toward the target within ``v_max``, ``a_max``; velocity-profile and halt
  modes: the reference speed ramps to the commanded one) and a PID on the
  position error ``e = (x_r − count)/counts_per_m`` [m]::

      τ = I − Kp·e − Kd·ė_f,   I ← I − Ki·e·dt   (ė_f: first-order filtered)

  In velocity mode the amplifier's PI loop (armature feedback: the true motor
  speed) replaces it; in torque mode the D/A command is used as is. The torque
  ``τ`` (positive hauling in) saturates at the limit; a disabled or faulted
  drive gives none and its brake holds;
* **winch** (semi-implicit Euler, stiction-exact Coulomb friction)::

      p = J·ω + dt·((r/N)·t − τ)
      ω⁺ = 0                                 if |p| ≤ dt·τ_c
      ω⁺ = (p − sign(p)·dt·τ_c) / (J + dt·b)  otherwise
      θ⁺ = θ + dt·ω⁺

  with ``τ_c`` the Coulomb torque plus the brake's when applied.

The state lives in three preallocated arrays (rows below, one column per
winch): parameters ``par`` (rows ``P_*``), float state ``st`` (``S_*``) and
integer state ``ist`` (``I_*``), plus the global vector ``glo`` (``G_*``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit

from robocrane._cabi import call_void2, f64_pointer, i64_pointer
from robocrane._jit import kernel

# -- parameter rows par[row, i] ---------------------------------------------------
P_RN = 0  # r/N: cable metres per motor radian
P_J = 1  # inertia at the motor shaft [kg·m²]
P_TC = 2  # Coulomb friction [N·m]
P_B = 3  # viscous friction [N·m·s/rad]
P_TLIM = 4  # motor torque limit [N·m]
P_EA = 5  # axial stiffness EA [N]
P_CD = 6  # cable damping coefficient [N·s/m]
P_CPM = 7  # counts per metre (signed)
P_LAM0 = 8  # unstretched length at θ = 0 [m]
P_KP = 9  # position loop [N·m/m]
P_KI = 10  # [N·m/(m·s)]
P_KD = 11  # [N·m·s/m]
P_DALPHA = 12  # derivative filter coefficient dt/(τ_d + dt)
P_KVP = 13  # velocity loop [N·m·s/rad]
P_KVI = 14  # [N·m/rad]
P_BRAKE = 15  # brake holding torque [N·m]
P_FERR = 16  # following-error limit [m]
P_ILIM = 17  # integrator limit [N·m]
P_A = 18  # rows 18..20: exit point a_i in {B} [m]
P_B_PT = 21  # rows 21..23: attachment point b_i in {P} [m]
N_P = 24

# -- float state rows st[row, i] -------------------------------------------------
S_THETA = 0  # motor angle, paying out positive [rad]
S_OMEGA = 1  # motor speed [rad/s]
S_LAM = 2  # unstretched length λ [m]
S_ENC = 3  # stretched cable past the roller since home [m]
S_T = 4  # tension [N]
S_TAU = 5  # applied motor torque, hauling in positive [N·m]
S_TAUCMD = 6  # D/A torque command [N·m]
S_XR = 7  # profile reference position [counts, continuous]
S_VR = 8  # profile reference speed [counts/s]
S_XT = 9  # position target [counts, continuous]
S_VT = 10  # velocity target [counts/s]
S_VMAX = 11  # [counts/s]
S_AMAX = 12  # [counts/s²]
S_INT = 13  # integrator [N·m]
S_DF = 14  # filtered error rate [m/s]
S_EPREV = 15  # previous error [m]
S_VSET = 16  # velocity-mode set-point, paying out positive [m/s]
S_FERR = 17  # following error x_r − count [counts]
S_L = 18  # cable length L at the start of the last step [m]
S_LDOT = 19  # its rate L̇ [m/s]
N_S = 20

# -- integer state rows ist[row, i] -----------------------------------------------
I_MODE = 0  # DriveMode
I_ENABLED = 1
I_FAULT = 2  # DriveFault bits (latched)
I_COUNT = 3  # counter, continuous (the raw value is this modulo 2**bits)
I_OFFSET = 4  # counter offset (initial value, injected jumps, lost counts)
I_STUCK = 5  # encoder stuck (fault injection)
I_CUT = 6  # cable carries no tension (fault injection)
I_DONE = 7  # trajectory complete
I_SAT = 8  # torque saturated in the last step
I_AMPCOND = 9  # amplifier fault condition present (fault injection)
I_DRIFT = 10  # counts the counter drifts by per servo-board step (fault injection)
N_I = 11

# -- global vector glo --------------------------------------------------------------
G_WRENCH = 0  # 6 entries: external force, moment about the platform origin, {B}
G_DT = 6  # servo-board step [s]
G_NSUB = 7  # board steps per physics step (a whole number)
N_G = 8

# -- addresses and sizes for run_native (int64 vector) -----------------------------------
M_STEP1 = 0  # address of mj_step1
M_STEP2 = 1  # address of mj_step2
M_MODEL = 2  # mjModel*
M_DATA = 3  # mjData*
M_QPOS = 4  # data.qpos (nq,)
M_QVEL = 5  # data.qvel (nv,)
M_QFRC = 6  # data.qfrc_applied (nv,)
M_NQ = 7
M_NV = 8
M_PAR = 9  # the plant's par (N_P, 6) float64
M_ST = 10  # st (N_S, 6) float64
M_IST = 11  # ist (N_I, 6) int64
M_GLO = 12  # glo (N_G,) float64
M_ROT = 13  # scratch (3, 3) float64
M_GEO = 14  # scratch (8,) float64
M_MASK = 15  # counter mask 2**bits − 1 (−1 for 64-bit counters)
M_HALF = 16  # 2**(bits − 1) (0 for 64-bit counters)
N_M = 17

MODE_OFF = 0
MODE_POSITION = 1
MODE_VELOCITY = 2
MODE_VELOCITY_PROFILE = 3
MODE_TORQUE = 4
MODE_HALT = 5
FAULT_FOLLOWING = 1
FAULT_AMPLIFIER = 2
FAULT_STOPPING = 1 | 2 | 4 | 16


@kernel(inline="always")
def _profile(i, dt, mode, st, ist):  # pragma: no cover - compiled
    """Advance the reference generator of drive ``i`` by one step."""
    a = st[S_AMAX, i]
    v = st[S_VR, i]
    if mode == MODE_POSITION:
        e = st[S_XT, i] - st[S_XR, i]
        if e == 0.0 and v == 0.0:  # holding
            ist[I_DONE, i] = 1
            return
        h = a * dt * dt
        vlim = a * dt * (math.sqrt(0.25 + 2.0 * abs(e) / h) - 0.5)
        vdes = min(st[S_VMAX, i], vlim)
        if e < 0.0:
            vdes = -vdes
        dv = min(max(vdes - v, -a * dt), a * dt)
        v += dv
        step = v * dt
        if e * step > 0.0 and abs(e) <= abs(step):  # arrives this step
            st[S_XR, i] = st[S_XT, i]
        else:
            st[S_XR, i] += step
        st[S_VR, i] = v
        ist[I_DONE, i] = 1 if (v == 0.0 and st[S_XR, i] == st[S_XT, i]) else 0
    else:  # velocity profile and halt: ramp the reference speed
        vt = st[S_VT, i]
        dv = min(max(vt - v, -a * dt), a * dt)
        v += dv
        st[S_VR, i] = v
        st[S_XR, i] += v * dt
        ist[I_DONE, i] = 1 if v == vt else 0


@kernel(inline="always")
def _servo(i, dt, par, st, ist):  # pragma: no cover - compiled
    """Motor torque of drive ``i`` this step (before saturation) [N·m, hauling in]."""
    mode = ist[I_MODE, i]
    if mode == MODE_TORQUE:
        return st[S_TAUCMD, i]
    cpm = par[P_CPM, i]
    if mode == MODE_VELOCITY:
        a_m = st[S_AMAX, i] / abs(cpm)
        vt = st[S_VT, i] / cpm
        vs = st[S_VSET, i]
        vs += min(max(vt - vs, -a_m * dt), a_m * dt)
        st[S_VSET, i] = vs
        ist[I_DONE, i] = 1 if vs == vt else 0
        ew = vs / par[P_RN, i] - st[S_OMEGA, i]
        u = st[S_INT, i] - par[P_KVP, i] * ew
        di = -par[P_KVI, i] * ew * dt
        st[S_XR, i] = ist[I_COUNT, i]
        st[S_VR, i] = vs * cpm
        st[S_FERR, i] = 0.0
    else:
        _profile(i, dt, mode, st, ist)
        ferr = st[S_XR, i] - ist[I_COUNT, i]
        st[S_FERR, i] = ferr
        e = ferr / cpm
        if abs(e) > par[P_FERR, i]:
            ist[I_FAULT, i] |= FAULT_FOLLOWING
        de = (e - st[S_EPREV, i]) / dt
        st[S_EPREV, i] = e
        st[S_DF, i] += par[P_DALPHA, i] * (de - st[S_DF, i])
        u = st[S_INT, i] - par[P_KP, i] * e - par[P_KD, i] * st[S_DF, i]
        di = -par[P_KI, i] * e * dt
    # conditional integration (anti-windup): not further into saturation
    lim = par[P_TLIM, i]
    if not ((u >= lim and di > 0.0) or (u <= -lim and di < 0.0)):
        ilim = par[P_ILIM, i]
        st[S_INT, i] = min(max(st[S_INT, i] + di, -ilim), ilim)
    return u


@kernel(inline="always")
def _rotation(qpos, rot):  # pragma: no cover - compiled
    """Rotation matrix of the free joint's quaternion ``qpos[3:7]`` (w x y z) into ``rot``."""
    qw, qx, qy, qz = qpos[3], qpos[4], qpos[5], qpos[6]
    nq = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw *= nq
    qx *= nq
    qy *= nq
    qz *= nq
    rot[0, 0] = 1.0 - 2.0 * (qy * qy + qz * qz)
    rot[0, 1] = 2.0 * (qx * qy - qw * qz)
    rot[0, 2] = 2.0 * (qx * qz + qw * qy)
    rot[1, 0] = 2.0 * (qx * qy + qw * qz)
    rot[1, 1] = 1.0 - 2.0 * (qx * qx + qz * qz)
    rot[1, 2] = 2.0 * (qy * qz - qw * qx)
    rot[2, 0] = 2.0 * (qx * qz - qw * qy)
    rot[2, 1] = 2.0 * (qy * qz + qw * qx)
    rot[2, 2] = 1.0 - 2.0 * (qx * qx + qy * qy)


@kernel(inline="always")
def _tension(i, length, ldot, par, st, ist):  # pragma: no cover - compiled
    """Tension of cable ``i`` at length ``length`` and rate ``ldot`` (the law of :func:`_cable`)."""
    lam = st[S_LAM, i]
    stretch = length - lam
    t = 0.0
    if stretch > 0.0 and ist[I_CUT, i] == 0:
        t = par[P_EA, i] * stretch / lam + par[P_CD, i] * (ldot - par[P_RN, i] * st[S_OMEGA, i])
        if t < 0.0:
            t = 0.0
    return t


@kernel(inline="always")
def _cable(i, qpos, qvel, rot, par, st, ist, geo):  # pragma: no cover - compiled
    """Geometry and tension of cable ``i``: fills ``geo = (L, L̇, u, r)`` and returns ``t``."""
    bx, by, bz = par[P_B_PT, i], par[P_B_PT + 1, i], par[P_B_PT + 2, i]
    rx = rot[0, 0] * bx + rot[0, 1] * by + rot[0, 2] * bz
    ry = rot[1, 0] * bx + rot[1, 1] * by + rot[1, 2] * bz
    rz = rot[2, 0] * bx + rot[2, 1] * by + rot[2, 2] * bz
    lx = par[P_A, i] - (qpos[0] + rx)
    ly = par[P_A + 1, i] - (qpos[1] + ry)
    lz = par[P_A + 2, i] - (qpos[2] + rz)
    length = math.sqrt(lx * lx + ly * ly + lz * lz)
    inv = 1.0 / length
    ux, uy, uz = lx * inv, ly * inv, lz * inv
    wlx, wly, wlz = qvel[3], qvel[4], qvel[5]
    wx = rot[0, 0] * wlx + rot[0, 1] * wly + rot[0, 2] * wlz
    wy = rot[1, 0] * wlx + rot[1, 1] * wly + rot[1, 2] * wlz
    wz = rot[2, 0] * wlx + rot[2, 1] * wly + rot[2, 2] * wlz
    pvx = qvel[0] + wy * rz - wz * ry
    pvy = qvel[1] + wz * rx - wx * rz
    pvz = qvel[2] + wx * ry - wy * rx
    ldot = -(ux * pvx + uy * pvy + uz * pvz)
    geo[0] = length
    geo[1] = ldot
    geo[2] = ux
    geo[3] = uy
    geo[4] = uz
    geo[5] = rx
    geo[6] = ry
    geo[7] = rz
    return _tension(i, length, ldot, par, st, ist)


@njit(cache=True, error_model="numpy")
def tensions_now(qpos, qvel, par, st, ist, out):  # pragma: no cover - compiled
    """Tensions at the current state (the law of :func:`substep`) into ``out`` [N]."""
    rot = np.empty((3, 3))
    geo = np.empty(8)
    _rotation(qpos, rot)
    for i in range(6):
        out[i] = _cable(i, qpos, qvel, rot, par, st, ist, geo)


@njit(cache=True, error_model="numpy")
def substep(dt, qpos, qvel, qfrc, par, st, ist, glo):  # pragma: no cover - compiled
    """One physics step of the six winches (``glo[G_NSUB]`` board steps of ``dt``);
    fills ``qfrc`` (MuJoCo ``qfrc_applied``) with the mean cable force over them."""
    _substep(dt, qpos, qvel, qfrc, par, st, ist, glo, np.empty((3, 3)), np.empty(8))


@kernel(inline="always")
def _board(i, dt, t, par, st, ist):  # pragma: no cover - compiled
    """One servo-board step of winch ``i`` under cable tension ``t``: board, motor
    torque, winch, drum, encoder."""
    lam = st[S_LAM, i]
    rn = par[P_RN, i]
    omega = st[S_OMEGA, i]
    if ist[I_AMPCOND, i] != 0:
        ist[I_FAULT, i] |= FAULT_AMPLIFIER
    braked = True
    u = 0.0
    if ist[I_ENABLED, i] != 0 and (ist[I_FAULT, i] & FAULT_STOPPING) == 0:
        u = _servo(i, dt, par, st, ist)
        braked = False
        if (ist[I_FAULT, i] & FAULT_STOPPING) != 0:  # faulted in this step
            u = 0.0
            braked = True
    if braked:
        ist[I_ENABLED, i] = 0
        ist[I_MODE, i] = MODE_OFF
    lim = par[P_TLIM, i]
    ist[I_SAT, i] = 0
    if u > lim:
        u = lim
        ist[I_SAT, i] = 1
    elif u < -lim:
        u = -lim
        ist[I_SAT, i] = 1
    st[S_TAU, i] = u
    # winch: semi-implicit Euler with stiction-exact Coulomb friction
    jm = par[P_J, i]
    tc = par[P_TC, i] + (par[P_BRAKE, i] if braked else 0.0)
    p = jm * omega + dt * (rn * t - u)
    if abs(p) <= dt * tc:
        omega = 0.0
    elif p > 0.0:
        omega = (p - dt * tc) / (jm + dt * par[P_B, i])
    else:
        omega = (p + dt * tc) / (jm + dt * par[P_B, i])
    st[S_OMEGA, i] = omega
    st[S_THETA, i] += dt * omega
    lam_new = par[P_LAM0, i] + rn * st[S_THETA, i]
    st[S_ENC, i] += (1.0 + t / par[P_EA, i]) * (lam_new - lam)
    st[S_LAM, i] = lam_new
    ist[I_OFFSET, i] += ist[I_DRIFT, i]
    if ist[I_STUCK, i] == 0:
        quantised = math.floor(par[P_CPM, i] * st[S_ENC, i] + 0.5)
        ist[I_COUNT, i] = ist[I_OFFSET, i] + np.int64(quantised)


@kernel()
def _substep(dt, qpos, qvel, qfrc, par, st, ist, glo, rot, geo):  # pragma: no cover - compiled
    """:func:`substep` with scratch arrays ``rot (3, 3)`` and ``geo (8,)``.

    Multi-rate: the platform's state is that of the start of the physics step;
    within it, board step ``k`` sees each cable at ``L + k·dt·L̇`` (the platform
    moving on at its current speed) and the platform gets the mean tension of
    the ``nsub`` board steps along the cable's direction at the start.
    """
    nsub = int(glo[G_NSUB])
    inv_n = 1.0 / nsub
    _rotation(qpos, rot)
    fx = glo[G_WRENCH]
    fy = glo[G_WRENCH + 1]
    fz = glo[G_WRENCH + 2]
    mx = glo[G_WRENCH + 3]
    my = glo[G_WRENCH + 4]
    mz = glo[G_WRENCH + 5]
    for i in range(6):
        # cable geometry and tension from the state at the start of the step
        t = _cable(i, qpos, qvel, rot, par, st, ist, geo)
        length = geo[0]
        ldot = geo[1]
        st[S_L, i] = length
        st[S_LDOT, i] = ldot
        _board(i, dt, t, par, st, ist)
        tsum = t
        for j in range(1, nsub):
            tj = _tension(i, length + j * dt * ldot, ldot, par, st, ist)
            _board(i, dt, tj, par, st, ist)
            tsum += tj
        t = tsum * inv_n
        st[S_T, i] = t
        # its force t·u at the attachment point, moment about the platform origin
        cx, cy, cz = t * geo[2], t * geo[3], t * geo[4]
        rx, ry, rz = geo[5], geo[6], geo[7]
        fx += cx
        fy += cy
        fz += cz
        mx += ry * cz - rz * cy
        my += rz * cx - rx * cz
        mz += rx * cy - ry * cx
    # generalised force on the free joint: (f, Rᵀ·m); nothing on the sensor plate
    for j in range(qfrc.shape[0]):
        qfrc[j] = 0.0
    qfrc[0] = fx
    qfrc[1] = fy
    qfrc[2] = fz
    qfrc[3] = rot[0, 0] * mx + rot[1, 0] * my + rot[2, 0] * mz
    qfrc[4] = rot[0, 1] * mx + rot[1, 1] * my + rot[2, 1] * mz
    qfrc[5] = rot[0, 2] * mx + rot[1, 2] * my + rot[2, 2] * mz



@njit(cache=True, inline="always")
def plant_arrays(meta):  # pragma: no cover - compiled
    """The plant's ``par``, ``st`` and ``ist`` from their addresses in ``meta``."""
    f64 = f64_pointer
    return (carray(f64(meta[M_PAR]), (N_P, 6)), carray(f64(meta[M_ST]), (N_S, 6)),
            carray(i64_pointer(meta[M_IST]), (N_I, 6)))


@njit(cache=True, error_model="numpy")
def run_native(n, meta):  # pragma: no cover - compiled
    """``n`` physics steps entirely in compiled code.

    ``meta`` (int64, rows ``M_*``) holds the addresses of ``mj_step1``,
    ``mj_step2``, the model, the data, MuJoCo's arrays and the plant's kernel
    arrays (which must live as long as ``meta``): two arguments, so the call
    from Python costs well under a microsecond.
    """
    f64, nv = f64_pointer, meta[M_NV]
    qpos = carray(f64(meta[M_QPOS]), (meta[M_NQ],))
    qvel = carray(f64(meta[M_QVEL]), (nv,))
    qfrc = carray(f64(meta[M_QFRC]), (nv,))
    par, st, ist = plant_arrays(meta)
    glo = carray(f64(meta[M_GLO]), (N_G,))
    rot = carray(f64(meta[M_ROT]), (3, 3))
    geo = carray(f64(meta[M_GEO]), (8,))
    _run(n, meta[M_STEP1], meta[M_STEP2], meta[M_MODEL], meta[M_DATA], qpos, qvel, qfrc, par,
         st, ist, glo, rot, geo)


@kernel()
def _run(n, step1, step2, model, data, qpos, qvel, qfrc, par, st, ist, glo, rot,
         geo):  # pragma: no cover - compiled
    """The loop of :func:`run_native` (no reference counting: see :mod:`robocrane._jit`)."""
    dt = glo[G_DT]
    for _ in range(n):
        call_void2(step1, model, data)
        _substep(dt, qpos, qvel, qfrc, par, st, ist, glo, rot, geo)
        call_void2(step2, model, data)
