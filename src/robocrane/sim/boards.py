"""The servo boards' command handlers and read-outs, compiled (numba).

These are what :class:`~robocrane.sim.drives.SimWinchDrives` and
:class:`~robocrane.sim.analog.SimAnalogInputs` call once or a few times per
control cycle; compiled, each costs a microsecond or two instead of tens in
Python. They only change the board state the physics loop
(:mod:`robocrane.sim.kernel`) runs on, which they find through the plant's
address vector ``meta`` (:attr:`SimulatedCrane.kernel_meta`): numba's
dispatcher checks each array argument on every call, so the fewer the cheaper.

Counter values on the interface are modulo ``2**bits``: ``mask = 2**bits − 1``
and ``half = 2**(bits−1)`` (both in ``meta``); for 64-bit counters ``mask = −1`` and int64
arithmetic wraps by itself. A raw target is reached the short way: the move is
the signed difference ``target − raw(count)`` in ``[−half, half)``.

Mode changes are bumpless: a drive entering a profile mode starts its
reference at the current count and speed with its integrator at the torque it
was applying; the torque path starts from the servo's last torque.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit

from robocrane._cabi import f64_pointer, i8_pointer, i32_pointer, u8_pointer
from robocrane.sim.kernel import (
    FAULT_STOPPING,
    I_COUNT,
    I_DONE,
    I_ENABLED,
    I_FAULT,
    I_MODE,
    I_SAT,
    M_HALF,
    M_MASK,
    M_NQ,
    M_QPOS,
    MODE_HALT,
    MODE_OFF,
    MODE_POSITION,
    MODE_TORQUE,
    MODE_VELOCITY,
    MODE_VELOCITY_PROFILE,
    P_CPM,
    P_RN,
    S_AMAX,
    S_DF,
    S_EPREV,
    S_FERR,
    S_INT,
    S_OMEGA,
    S_T,
    S_TAU,
    S_TAUCMD,
    S_VMAX,
    S_VR,
    S_VSET,
    S_VT,
    S_XR,
    S_XT,
    plant_arrays,
)

FAULT_COMMAND = 8
#: (flag, CiA 402 error code) in order of precedence for DriveStatus.fault_code
_CODES = ((2, 0x2310), (4, 0x7305), (1, 0x8611), (16, 0x8100), (8, 0x6320))


@njit(cache=True)
def _ok(ist, i):  # pragma: no cover - compiled
    return ist[I_ENABLED, i] != 0 and (ist[I_FAULT, i] & FAULT_STOPPING) == 0


@njit(cache=True)
def _speed(par, st, ist, i):  # pragma: no cover - compiled
    """What drive ``i`` is doing now, as a cable speed [counts/s]."""
    mode = ist[I_MODE, i]
    if mode == MODE_POSITION or mode == MODE_VELOCITY_PROFILE or mode == MODE_HALT:
        return st[S_VR, i]
    if mode == MODE_VELOCITY:
        return st[S_VSET, i] * par[P_CPM, i]
    return st[S_OMEGA, i] * par[P_RN, i] * par[P_CPM, i]


@njit(cache=True)
def _enter_profile(par, st, ist, i):  # pragma: no cover - compiled
    mode = ist[I_MODE, i]
    if mode == MODE_POSITION or mode == MODE_VELOCITY_PROFILE or mode == MODE_HALT:
        return
    st[S_VR, i] = _speed(par, st, ist, i)
    st[S_XR, i] = ist[I_COUNT, i]
    st[S_INT, i] = st[S_TAU, i]
    st[S_DF, i] = 0.0
    st[S_EPREV, i] = 0.0


@njit(cache=True)
def _start(ist, i, mode):  # pragma: no cover - compiled
    ist[I_FAULT, i] &= ~FAULT_COMMAND
    ist[I_MODE, i] = mode
    ist[I_DONE, i] = 0


@njit(cache=True)
def _refuse(ist, i):  # pragma: no cover - compiled
    ist[I_FAULT, i] |= FAULT_COMMAND


@njit(cache=True)
def enable(meta, vmax, amax):  # pragma: no cover - compiled
    """Enable drives without a stopping fault, holding their counts; the
    integrator holds the current tension ((r/N)·t, "torque proving")."""
    par, st, ist = plant_arrays(meta)
    for i in range(6):
        if ist[I_ENABLED, i] != 0 or (ist[I_FAULT, i] & FAULT_STOPPING) != 0:
            continue
        ist[I_ENABLED, i] = 1
        ist[I_MODE, i] = MODE_POSITION
        ist[I_DONE, i] = 1
        st[S_XR, i] = ist[I_COUNT, i]
        st[S_XT, i] = ist[I_COUNT, i]
        st[S_VR, i] = 0.0
        st[S_INT, i] = par[P_RN, i] * st[S_T, i]
        st[S_TAU, i] = st[S_INT, i]
        st[S_DF, i] = 0.0
        st[S_EPREV, i] = 0.0
        st[S_VMAX, i] = vmax[i]
        st[S_AMAX, i] = amax[i]


@njit(cache=True)
def command_position(meta, target, vmax, amax):  # pragma: no cover - compiled
    """Trapezoidal moves to raw targets; refused drives get the COMMAND flag."""
    par, st, ist = plant_arrays(meta)
    mask, half = meta[M_MASK], meta[M_HALF]
    for i in range(6):
        v, a = vmax[i], amax[i]
        if not (_ok(ist, i) and math.isfinite(v) and v > 0.0 and math.isfinite(a) and a > 0.0):
            _refuse(ist, i)
            continue
        here = ist[I_COUNT, i]
        d = (target[i] - (here & mask)) & mask
        if half > 0 and d >= half:
            d -= 2 * half
        _enter_profile(par, st, ist, i)
        st[S_XT, i] = here + d
        st[S_VMAX, i] = v
        st[S_AMAX, i] = a
        _start(ist, i, MODE_POSITION)


@njit(cache=True)
def command_velocity(meta, vel, amax, armature):  # pragma: no cover - compiled
    """Velocity mode (``armature``: amplifier velocity loop) or velocity profiling."""
    par, st, ist = plant_arrays(meta)
    for i in range(6):
        v, a = vel[i], amax[i]
        if not (_ok(ist, i) and math.isfinite(v) and math.isfinite(a) and a > 0.0):
            _refuse(ist, i)
            continue
        if armature:
            if ist[I_MODE, i] != MODE_VELOCITY:
                st[S_VSET, i] = _speed(par, st, ist, i) / par[P_CPM, i]
                st[S_INT, i] = st[S_TAU, i]
            mode = MODE_VELOCITY
        else:
            _enter_profile(par, st, ist, i)
            mode = MODE_VELOCITY_PROFILE
        st[S_VT, i] = v
        st[S_AMAX, i] = a
        _start(ist, i, mode)


@njit(cache=True)
def select_torque_path(meta):  # pragma: no cover - compiled
    _, st, ist = plant_arrays(meta)
    for i in range(6):
        if not _ok(ist, i):
            _refuse(ist, i)
            continue
        st[S_TAUCMD, i] = st[S_TAU, i]
        _start(ist, i, MODE_TORQUE)


@njit(cache=True)
def write_torques(meta, tau):  # pragma: no cover - compiled
    _, st, ist = plant_arrays(meta)
    for i in range(6):
        if math.isfinite(tau[i]):
            st[S_TAUCMD, i] = tau[i]
            ist[I_FAULT, i] &= ~FAULT_COMMAND
        else:
            st[S_TAUCMD, i] = 0.0
            _refuse(ist, i)


@njit(cache=True)
def halt_all(meta, amax, dt):  # pragma: no cover - compiled
    """Synchronised stop in ``n`` whole servo cycles (see SimWinchDrives.halt_all)."""
    par, st, ist = plant_arrays(meta)
    speeds = np.empty(6)
    t_stop = 0.0
    for i in range(6):
        speeds[i] = _speed(par, st, ist, i)
        a = amax[i]
        if _ok(ist, i) and math.isfinite(a) and a > 0.0:
            t_stop = max(t_stop, abs(speeds[i]) / a)
    n = max(1, math.ceil(t_stop / dt - 1e-9))
    for i in range(6):
        if not _ok(ist, i):
            continue
        _enter_profile(par, st, ist, i)
        st[S_VR, i] = speeds[i]
        st[S_VT, i] = 0.0
        decel = abs(speeds[i]) / (n * dt) * (1.0 + 1e-9)
        st[S_AMAX, i] = decel if decel > 0.0 else 1.0
        _start(ist, i, MODE_HALT)


@njit(cache=True)
def disable(meta):  # pragma: no cover - compiled
    _, _, ist = plant_arrays(meta)
    for i in range(6):
        ist[I_ENABLED, i] = 0
        ist[I_MODE, i] = MODE_OFF


@njit(cache=True)
def read_counts(meta, out):  # pragma: no cover - compiled
    _, _, ist = plant_arrays(meta)
    mask = meta[M_MASK]
    for i in range(6):
        out[i] = ist[I_COUNT, i] & mask


@njit(cache=True)
def status_into(meta, enabled, mode, flags, code, done, sat, brake, ferr):  # pragma: no cover
    """The six boards' status into the arrays of a ``DriveStatus``."""
    _, st, ist = plant_arrays(meta)
    for i in range(6):
        f = ist[I_FAULT, i]
        enabled[i] = ist[I_ENABLED, i] != 0
        brake[i] = not enabled[i]
        mode[i] = ist[I_MODE, i]
        flags[i] = f
        c = 0
        for flag, value in _CODES:
            if f & flag:
                c = value
                break
        code[i] = c
        done[i] = ist[I_DONE, i] != 0
        sat[i] = ist[I_SAT, i] != 0
        ferr[i] = st[S_FERR, i]


STATUS_DTYPES = (np.dtype(np.bool_), np.dtype(np.int8), np.dtype(np.int32), np.dtype(np.int32),
                 np.dtype(np.bool_), np.dtype(np.bool_), np.dtype(np.bool_), np.dtype(np.float64))
"""The dtypes of the arrays :func:`status_at` fills, in ``DriveStatus`` order (enabled,
mode, fault_flags, fault_code, trajectory_complete, saturated, brake_applied,
following_error_counts)."""


@njit(cache=True)
def status_at(meta, addr):  # pragma: no cover - compiled
    """:func:`status_into` with the eight output arrays given by address (``addr``,
    dtypes :data:`STATUS_DTYPES`; booleans as bytes)."""
    status_into(meta, carray(u8_pointer(addr[0]), (6,)), carray(i8_pointer(addr[1]), (6,)),
                carray(i32_pointer(addr[2]), (6,)), carray(i32_pointer(addr[3]), (6,)),
                carray(u8_pointer(addr[4]), (6,)), carray(u8_pointer(addr[5]), (6,)),
                carray(u8_pointer(addr[6]), (6,)), carray(f64_pointer(addr[7]), (6,)))


@njit(cache=True)
def analog_into(out, external, noise, failed, cells, tensions, cell_offset, cell_scale,
                fs_channel, fs_volts, range_v):  # pragma: no cover - compiled
    """Channel voltages: external values, the force sensor, load cells, noise, clip, NaN."""
    for c in range(out.shape[0]):
        out[c] = external[c]
    if fs_channel >= 0:
        out[fs_channel] = fs_volts
    for j in range(cells.shape[0]):
        out[cells[j]] = cell_offset + cell_scale * tensions[j]
    for c in range(out.shape[0]):
        out[c] = min(max(out[c] + noise[c], -range_v), range_v)
        if failed[c]:
            out[c] = np.nan


#: rows of the simulated A/D's buffer (:func:`analog_read`) and its parameters (last row)
A_EXTERNAL, A_NOISE, A_FAILED, A_PARAMS = range(4)
AP_CELL_OFFSET, AP_CELL_SCALE, AP_FS_CHANNEL, AP_FS_OFFSET, AP_FS_SCALE, AP_RANGE, \
    AP_PLATE_Q, AP_TENSION_ROW = range(8)


@njit(cache=True)
def analog_read(out, buf, cells, meta):  # pragma: no cover - compiled
    """:func:`analog_into` with its inputs packed: ``buf`` rows are the external
    voltages, the noise, the failed flags (non-zero: NaN) and the parameters
    (``AP_*``); the force sensor's voltage comes from the plate's joint in MuJoCo's
    ``qpos`` and the load-cell tensions from the plant state's tension row."""
    _, state, _ = plant_arrays(meta)
    qpos = carray(f64_pointer(meta[M_QPOS]), (meta[M_NQ],))
    par = buf[A_PARAMS]
    fs_volts = par[AP_FS_OFFSET] + par[AP_FS_SCALE] * -qpos[np.int64(par[AP_PLATE_Q])]
    analog_into(out, buf[A_EXTERNAL], buf[A_NOISE], buf[A_FAILED], cells,
                state[np.int64(par[AP_TENSION_ROW])], par[AP_CELL_OFFSET], par[AP_CELL_SCALE],
                np.int64(par[AP_FS_CHANNEL]), fs_volts, par[AP_RANGE])
