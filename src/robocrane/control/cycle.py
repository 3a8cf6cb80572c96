"""The controller's per-cycle state in two contiguous buffers, and one compiled call per stage.

Every argument of a compiled call costs its type dispatch and unboxing (about
0.3–0.5 µs each on the target machine), and every distinct array a cycle
touches is another object for the caches to hold. So the arrays the compiled
stages read and write live in one float64 buffer and one int64 buffer
(:class:`StatePack`); the controller keeps its familiar attributes as *views*
into them, and each stage (:func:`sense_stage`, :func:`estimate_stage`,
:func:`qp_stage`, :func:`check_stage`, :func:`output_stage`) is one call that
takes the two buffers (and the few values that belong to a device) and carves
its arguments out of them by fixed offsets before calling the kernels of
:mod:`robocrane.control.kernels` and :mod:`robocrane.control.qp` unchanged.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robocrane._jit import kernel
from robocrane._kernels import FK_WORKSPACE, fk_newton
from robocrane.control.commands import operator_twist
from robocrane.control.dualqp import workspace_sizes
from robocrane.control.kernels import SENSE_PARAMS, sense, setpoint_counts
from robocrane.control.profiles import SNAP_M_S
from robocrane.control.qp import (
    MAX_CLEARANCE_ROWS,
    N_ROWS,
    N_VARS,
    PARAMS,
    finish_qp_step,
    prepare_solve_qp,
)
from robocrane.control.views import view2d

N_CHANNELS = 16
"""A/D channels the controller reads."""
# (numba's on-disk cache checks only a function's own source file: the offsets below are
# compiled into this module's stage functions as constants, and the kernels they call
# are linked in. A change of the layout or of a kernel in another module must come
# with an edit of this file, or a stale cache keeps the old offsets and code.)
GI_FLOATS, GI_INTS = workspace_sizes(N_VARS, N_ROWS)

#: scalars in the float buffer (``scalars``)
SCALARS = ("t_min", "t_max", "min_plane_distance", "plane_d", "fk_tol", "fk_max_residual",
           "platform_speed", "platform_angular_speed")
#: scalars in the int buffer (``iscalars``)
ISCALARS = ("bits", "n_cells", "max_halvings", "fk_max_iterations")

F_FIELDS: tuple[tuple[str, tuple[int, ...]], ...] = (
    # constants of the model and the settings
    ("base_points", (6, 3)), ("platform_points", (6, 3)), ("gravity", (3,)), ("masses", (2,)),
    ("coms", (2, 3)), ("extra", (6,)), ("plane_n", (3,)), ("home_lengths", (6,)),
    ("cpm", (6,)), ("weights", (6,)), ("qp_params", (len(PARAMS),)),
    ("sense_params", (len(SENSE_PARAMS),)), ("scalars", (len(SCALARS),)),
    ("gi_settings", (3,)),
    # sense
    ("lengths_meas", (6,)), ("lengths_prev", (6,)), ("lspeed_meas", (6,)),
    ("analog_buf", (N_CHANNELS,)), ("t_meas", (6,)), ("axes", (6,)), ("sense_out", (3,)),
    # estimate
    ("pose_est", (4, 4)), ("pose_guess", (4, 4)), ("fk_info", (3,)), ("fk_ws", (FK_WORKSPACE,)),
    # decide
    ("tool_pose", (4, 4)),
    # qp
    ("pose_cmd", (4, 4)), ("w_mat", (6, 6)), ("lengths_cmd", (6,)), ("tensions_cmd", (6,)),
    ("j_t", (6, 6)), ("ws_state", (150,)), ("attach_r", (6, 3)), ("plane_dist", (6,)),
    ("t_lo_est", (6,)), ("t_hi_est", (6,)), ("h", (N_VARS, N_VARS)), ("g", (N_VARS,)),
    ("c", (N_ROWS, N_VARS)), ("lower", (N_VARS + N_ROWS,)), ("upper", (N_VARS + N_ROWS,)),
    ("xi_des", (6,)), ("xi_prev", (6,)), ("lspeed_prev", (6,)),
    ("clear_grad", (MAX_CLEARANCE_ROWS, 6)), ("clear_d", (MAX_CLEARANCE_ROWS,)),
    ("x", (N_VARS,)), ("gi_ws", (GI_FLOATS,)), ("gi_scratch", (N_VARS,)), ("xi", (6,)),
    # check
    ("pose_next", (4, 4)), ("tensions_next", (6,)), ("ws_check", (120,)), ("lspeed_cmd", (6,)),
    ("lengths_next", (6,)), ("step_info", (4,)), ("lspeed_target", (6,)),
    # shape and output (the profile generator's set-point state, profiles.STATE_SIZE)
    ("sp_state", (19,)),
)
I_FIELDS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("iscalars", (len(ISCALARS),)), ("raw_counts", (6,)), ("last_raw", (6,)),
    ("counts", (6,)), ("cells", (6,)), ("gi_iws", (GI_INTS,)), ("setpoint_counts", (6,)),
)


def _layout(fields: tuple[tuple[str, tuple[int, ...]], ...]) -> tuple[dict[str, int], int]:
    offsets: dict[str, int] = {}
    n = 0
    for name, shape in fields:
        offsets[name] = n
        n += int(np.prod(shape))
    return offsets, n


F_OFFSETS, F_SIZE = _layout(F_FIELDS)
I_OFFSETS, I_SIZE = _layout(I_FIELDS)
_F_SHAPES = dict(F_FIELDS)
_I_SHAPES = dict(I_FIELDS)

# compile-time offsets for the stage calls
_A = F_OFFSETS["base_points"]
_B = F_OFFSETS["platform_points"]
_GRAV = F_OFFSETS["gravity"]
_MASSES = F_OFFSETS["masses"]
_COMS = F_OFFSETS["coms"]
_EXTRA = F_OFFSETS["extra"]
_PLANE_N = F_OFFSETS["plane_n"]
_HOME = F_OFFSETS["home_lengths"]
_CPM = F_OFFSETS["cpm"]
_WEIGHTS = F_OFFSETS["weights"]
_QP_PARAMS = F_OFFSETS["qp_params"]
_N_QP_PARAMS = len(PARAMS)
_SENSE_PARAMS = F_OFFSETS["sense_params"]
_N_SENSE_PARAMS = len(SENSE_PARAMS)
_SC = F_OFFSETS["scalars"]
_GI_SETTINGS = F_OFFSETS["gi_settings"]
_L_MEAS = F_OFFSETS["lengths_meas"]
_L_PREV = F_OFFSETS["lengths_prev"]
_LS_MEAS = F_OFFSETS["lspeed_meas"]
_ANALOG = F_OFFSETS["analog_buf"]
_T_MEAS = F_OFFSETS["t_meas"]
_AXES = F_OFFSETS["axes"]
_SENSE_OUT = F_OFFSETS["sense_out"]
_POSE_EST = F_OFFSETS["pose_est"]
_POSE_GUESS = F_OFFSETS["pose_guess"]
_FK_INFO = F_OFFSETS["fk_info"]
_FK_WS = F_OFFSETS["fk_ws"]
_POSE_CMD = F_OFFSETS["pose_cmd"]
_TOOL_POSE = F_OFFSETS["tool_pose"]
_W_MAT = F_OFFSETS["w_mat"]
_L_CMD = F_OFFSETS["lengths_cmd"]
_T_CMD = F_OFFSETS["tensions_cmd"]
_J_T = F_OFFSETS["j_t"]
_WS_STATE = F_OFFSETS["ws_state"]
_ATTACH_R = F_OFFSETS["attach_r"]
_PLANE_DIST = F_OFFSETS["plane_dist"]
_T_LO = F_OFFSETS["t_lo_est"]
_T_HI = F_OFFSETS["t_hi_est"]
_H = F_OFFSETS["h"]
_G = F_OFFSETS["g"]
_C = F_OFFSETS["c"]
_LOWER = F_OFFSETS["lower"]
_UPPER = F_OFFSETS["upper"]
_XI_DES = F_OFFSETS["xi_des"]
_XI_PREV = F_OFFSETS["xi_prev"]
_LS_PREV = F_OFFSETS["lspeed_prev"]
_CLEAR_GRAD = F_OFFSETS["clear_grad"]
_CLEAR_D = F_OFFSETS["clear_d"]
_X = F_OFFSETS["x"]
_GI_WS = F_OFFSETS["gi_ws"]
_GI_SCRATCH = F_OFFSETS["gi_scratch"]
_XI = F_OFFSETS["xi"]
_POSE_NEXT = F_OFFSETS["pose_next"]
_T_NEXT = F_OFFSETS["tensions_next"]
_WS_CHECK = F_OFFSETS["ws_check"]
_LS_CMD = F_OFFSETS["lspeed_cmd"]
_L_NEXT = F_OFFSETS["lengths_next"]
_STEP_INFO = F_OFFSETS["step_info"]
_LS_TARGET = F_OFFSETS["lspeed_target"]
_SP_POS = F_OFFSETS["sp_state"]  # (its first six: the set-point positions)
_NV = N_VARS
_NR = N_ROWS
_NB = N_VARS + N_ROWS
_NCR = MAX_CLEARANCE_ROWS
_GIF = GI_FLOATS
_GII = GI_INTS
_FKW = FK_WORKSPACE
_NCH = N_CHANNELS

_ISC = I_OFFSETS["iscalars"]
_RAW = I_OFFSETS["raw_counts"]
_LAST_RAW = I_OFFSETS["last_raw"]
_COUNTS = I_OFFSETS["counts"]
_CELLS = I_OFFSETS["cells"]
_GI_IWS = I_OFFSETS["gi_iws"]
_SP_COUNTS = I_OFFSETS["setpoint_counts"]

(SC_T_MIN, SC_T_MAX, SC_D_MIN, SC_PLANE_D, SC_FK_TOL, SC_FK_MAX_RES, SC_V_PLAT,
 SC_W_PLAT) = range(len(SCALARS))
(IS_BITS, IS_N_CELLS, IS_MAX_HALVINGS, IS_FK_MAX_IT) = range(len(ISCALARS))


class StatePack:
    """The two buffers; :meth:`f` and :meth:`i` hand out named views (optionally filled)."""

    def __init__(self) -> None:
        self.fbuf = np.zeros(F_SIZE)
        self.ibuf = np.zeros(I_SIZE, dtype=np.int64)

    def f(self, name: str, value: ArrayLike | None = None) -> NDArray[np.float64]:
        """The float view ``name`` (its declared shape), set to ``value`` when given."""
        off = F_OFFSETS[name]
        shape = _F_SHAPES[name]
        v = self.fbuf[off:off + int(np.prod(shape))].reshape(shape)
        if value is not None:
            v[...] = value
        return v

    def i(self, name: str, value: ArrayLike | None = None) -> NDArray[np.int64]:
        """The int view ``name`` (its declared shape), set to ``value`` when given."""
        off = I_OFFSETS[name]
        shape = _I_SHAPES[name]
        v = self.ibuf[off:off + int(np.prod(shape))].reshape(shape)
        if value is not None:
            v[...] = value
        return v


@kernel(error_model="python", inline="always")
def _m(buf, off, rows, cols):  # pragma: no cover - compiled
    return view2d(buf, off, rows, cols)


@kernel(error_model="python")
def sense_stage(fb, ib, fault_flags, axes_in):  # pragma: no cover - compiled
    """:func:`~robocrane.control.kernels.sense` on the packed state."""
    nc = ib[_ISC + IS_N_CELLS]
    return sense(ib[_RAW:_RAW + 6], ib[_LAST_RAW:_LAST_RAW + 6], ib[_COUNTS:_COUNTS + 6],
                 ib[_ISC + IS_BITS], fb[_CPM:_CPM + 6], fb[_HOME:_HOME + 6],
                 fb[_L_MEAS:_L_MEAS + 6], fb[_L_PREV:_L_PREV + 6], fb[_LS_MEAS:_LS_MEAS + 6],
                 fb[_ANALOG:_ANALOG + _NCH], ib[_CELLS:_CELLS + nc], fb[_T_MEAS:_T_MEAS + 6],
                 fault_flags, axes_in, fb[_AXES:_AXES + 6],
                 fb[_SENSE_PARAMS:_SENSE_PARAMS + _N_SENSE_PARAMS],
                 fb[_SENSE_OUT:_SENSE_OUT + 3])


@kernel(error_model="python")
def estimate_stage(fb, ib):  # pragma: no cover - compiled
    """Forward kinematics from the measured lengths, warm-started from ``pose_guess``,
    into ``pose_est`` (``fk_info``: status, iterations, residual). When it converged
    or its residual is acceptable the guess moves to the estimate; returns whether."""
    pose_est = _m(fb, _POSE_EST, 4, 4)
    guess = _m(fb, _POSE_GUESS, 4, 4)
    info = fb[_FK_INFO:_FK_INFO + 3]
    fk_newton(_m(fb, _A, 6, 3), _m(fb, _B, 6, 3), fb[_L_MEAS:_L_MEAS + 6], guess,
              fb[_SC + SC_FK_TOL], ib[_ISC + IS_FK_MAX_IT], pose_est, info,
              fb[_FK_WS:_FK_WS + _FKW])
    if int(info[0]) == 0 or float(info[2]) <= fb[_SC + SC_FK_MAX_RES]:
        for i in range(4):
            for j in range(4):
                guess[i, j] = pose_est[i, j]
        return True
    return False


@kernel(error_model="python")
def twist_stage(fb, rate, frame):  # pragma: no cover - compiled
    """:func:`~robocrane.control.commands.operator_twist` of the packed axes at the
    commanded pose into ``xi_des``."""
    operator_twist(fb[_AXES:_AXES + 6], rate, fb[_SC + SC_V_PLAT], fb[_SC + SC_W_PLAT], frame,
                   _m(fb, _POSE_CMD, 4, 4), _m(fb, _TOOL_POSE, 4, 4), fb[_XI_DES:_XI_DES + 6])


@kernel(error_model="python")
def qp_stage(fb, ib, n_clear, use_cells):  # pragma: no cover - compiled
    """:func:`~robocrane.control.qp.prepare_solve_qp` (with the ``gi`` solver's
    workspaces) on the packed state."""
    return prepare_solve_qp(
        _m(fb, _POSE_CMD, 4, 4), _m(fb, _A, 6, 3), _m(fb, _B, 6, 3), fb[_GRAV:_GRAV + 3],
        fb[_MASSES:_MASSES + 2], _m(fb, _COMS, 2, 3), fb[_EXTRA:_EXTRA + 6], _m(fb, _W_MAT, 6, 6),
        fb[_L_CMD:_L_CMD + 6], fb[_T_CMD:_T_CMD + 6], _m(fb, _J_T, 6, 6),
        fb[_WS_STATE:_WS_STATE + 150], fb[_PLANE_N:_PLANE_N + 3], fb[_SC + SC_PLANE_D],
        _m(fb, _ATTACH_R, 6, 3), fb[_PLANE_DIST:_PLANE_DIST + 6], fb[_T_MEAS:_T_MEAS + 6],
        use_cells, fb[_T_LO:_T_LO + 6], fb[_T_HI:_T_HI + 6], _m(fb, _H, _NV, _NV),
        fb[_G:_G + _NV], _m(fb, _C, _NR, _NV), fb[_LOWER:_LOWER + _NB], fb[_UPPER:_UPPER + _NB],
        fb[_XI_DES:_XI_DES + 6], fb[_XI_PREV:_XI_PREV + 6], fb[_LS_PREV:_LS_PREV + 6],
        _m(fb, _CLEAR_GRAD, _NCR, 6), fb[_CLEAR_D:_CLEAR_D + _NCR], n_clear,
        fb[_WEIGHTS:_WEIGHTS + 6], fb[_QP_PARAMS:_QP_PARAMS + _N_QP_PARAMS], fb[_X:_X + _NV],
        fb[_GI_WS:_GI_WS + _GIF], ib[_GI_IWS:_GI_IWS + _GII], fb[_GI_SETTINGS:_GI_SETTINGS + 3],
        fb[_GI_SCRATCH:_GI_SCRATCH + _NV], fb[_XI:_XI + 6])


@kernel(error_model="python", inline="always")
def _check(fb, ib, qp_ok):  # pragma: no cover - compiled
    finish_qp_step(
        _m(fb, _POSE_CMD, 4, 4), fb[_XI:_XI + 6], fb[_QP_PARAMS + 4], _m(fb, _A, 6, 3),
        _m(fb, _B, 6, 3), fb[_GRAV:_GRAV + 3], fb[_MASSES:_MASSES + 2], _m(fb, _COMS, 2, 3),
        fb[_EXTRA:_EXTRA + 6], fb[_SC + SC_T_MIN], fb[_SC + SC_T_MAX], fb[_PLANE_N:_PLANE_N + 3],
        fb[_SC + SC_PLANE_D], fb[_SC + SC_D_MIN], ib[_ISC + IS_MAX_HALVINGS],
        _m(fb, _POSE_NEXT, 4, 4), fb[_T_NEXT:_T_NEXT + 6], fb[_WS_CHECK:_WS_CHECK + 120],
        _m(fb, _W_MAT, 6, 6), fb[_LS_CMD:_LS_CMD + 6], fb[_LS_PREV:_LS_PREV + 6],
        fb[_XI_PREV:_XI_PREV + 6], fb[_L_NEXT:_L_NEXT + 6], fb[_STEP_INFO:_STEP_INFO + 4],
        _m(fb, _C, _NR, _NV), fb[_LOWER:_LOWER + _NB], fb[_UPPER:_UPPER + _NB], fb[_X:_X + _NV],
        qp_ok)
    # the profile generator's target speeds: tiny ones snapped to zero
    for i in range(6):
        v = fb[_LS_CMD + i]
        fb[_LS_TARGET + i] = 0.0 if abs(v) < SNAP_M_S else v


@kernel(error_model="python")
def check_stage(fb, ib, qp_ok):  # pragma: no cover - compiled
    """:func:`~robocrane.control.qp.finish_qp_step` on the packed state, then the
    commanded cable speeds snapped as :meth:`WinchProfiles.update` does, into
    ``lspeed_target``."""
    _check(fb, ib, qp_ok)


@kernel(error_model="python", inline="always")
def _output_counts(fb, ib):  # pragma: no cover - compiled
    setpoint_counts(fb[_SP_POS:_SP_POS + 6], fb[_HOME:_HOME + 6], fb[_CPM:_CPM + 6],
                    ib[_ISC + IS_BITS], ib[_SP_COUNTS:_SP_COUNTS + 6])


@kernel(error_model="python")
def output_stage(fb, ib):  # pragma: no cover - compiled
    """The profile's position set-points → raw counter values (``setpoint_counts``)."""
    _output_counts(fb, ib)
