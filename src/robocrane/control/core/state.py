"""The controller's per-cycle state: typed records in one buffer, declared once here.

Every array the compiled stages read or write is a field of one numpy structured
array (:data:`STATE`, one element) made of sub-records — the model's constants, the
settings, and one record per stage's data. numpy computes every offset from these
declarations; the compiled stages take the state (one argument, cheap to pass) and
hand its sub-records (``s.model``, ``s.qp``, …) to kernels that read fields *by
name*, so no offset is written anywhere else and a field cannot be misread. Python
code gets views of the same memory from :class:`StatePack`.

The records, in the order of the cycle:

* ``model`` — geometry, loads and limits of the crane (constant);
* ``settings`` — what the kernels are tuned with (constant but for the QP's
  clearance, set per cycle by mode);
* ``meas`` — what sense made of the devices' readings;
* ``est`` — the pose estimate;
* ``cmd`` — the commanded motion: the commanded pose, the target, shaped and taken
  twists, and the set-points (the commanded pose's cable lengths, speeds and their
  rates);
* ``qp`` — the QP's inputs at the commanded pose and its arrays;
* ``check`` — the exact check's result;
* ``out`` — the counts sent to the drives;
* ``ws`` — scratch space of the kernels.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane._kernels import FK_WORKSPACE
from robocrane.control.core.check import CHECK_WORKSPACE
from robocrane.control.core.qp import MAX_CLEARANCE_ROWS, N_ROWS, N_VARS, QP_PARAMS
from robocrane.control.core.statics import STATICS_WORKSPACE
from robocrane.control.core.supervise import SUPERVISION_WORKSPACE
from robocrane.control.dualqp import SETTINGS as GI_SETTINGS
from robocrane.control.dualqp import workspace_sizes

F8 = np.float64
I8 = np.int64
N_CHANNELS = 16
"""A/D channels the controller reads."""
GI_FLOATS, GI_INTS = workspace_sizes(N_VARS, N_ROWS)


def record(*fields: tuple[Any, ...]) -> np.dtype:
    """A record type from ``(name, dtype)`` or ``(name, dtype, shape)`` fields (aligned)."""
    return np.dtype(list(fields), align=True)


MODEL = record(
    ("base_points", F8, (6, 3)),          # exit points a_i in {B} [m]
    ("platform_points", F8, (6, 3)),      # attachment points b_i in {P} [m]
    ("gravity", F8, (3,)),                # [m/s²] in {B}
    ("masses", F8, (2,)),                 # platform, payload [kg]
    ("coms", F8, (2, 3)),                 # their centres of mass in {P} [m]
    ("inertias", F8, (2, 3, 3)),          # their inertias about their centres, in {P}
    ("extra", F8, (6,)),                  # an added wrench (f, m) about the platform origin
    ("plane_n", F8, (3,)),                # the upper plane n·x = d (the exit points')
    ("plane_d", F8),
    ("home_lengths", F8, (6,)),           # cable lengths at home [m]
    ("counts_per_m", F8, (6,)),
    ("counter_bits", I8),
    ("t_min_n", F8),
    ("t_max_n", F8),
    ("min_plane_distance_m", F8),
    ("platform_speed_m_s", F8),
    ("platform_angular_speed_rad_s", F8),
    ("plate", F8, (3,)),                  # the force-sensor plate's centre in {P} [m]
)
"""The crane model's constants the kernels need."""

SENSE_SETTINGS = record(
    ("dt_s", F8),                         # control period
    ("encoder_jump_m", F8),               # a larger length change in one cycle is a fault
    ("force_range_n", F8),                # a contact force outside ±this is a sensor fault
    ("force_channel", I8),                # the force sensor's A/D channel (−1: none)
    ("force_offset_v", F8),
    ("force_scale_v_per_m", F8),
    ("force_stiffness_n_m", F8),
    ("cell_offset_v", F8),                # load cells: V = offset + scale·t
    ("cell_scale_v_per_n", F8),
    ("n_cells", I8),                      # load-cell channels in meas.cells (0 or 6)
    ("has_analog", I8),                   # an A/D is read
    ("stopping_fault_mask", I8),          # drive fault bits that stop the crane
)
"""The sense stage's settings."""

SUPERVISION_SETTINGS = record(
    ("dt_s", F8),
    ("n_cells", I8),                      # load cells read (0 or 6)
    ("slack_n", F8),                      # a load cell below this is slack...
    ("slack_expect_n", F8),               # ...when the model expects at least this
    ("slack_cycles", I8),
    ("stuck_counts", F8),                 # commanded counts without a count: stuck encoder...
    ("stuck_counts_blind", F8),           # ...without the load cells' evidence
    ("stuck_tension_n", F8),              # ...when the load cell is this far off the model
    ("divergence_m", F8),                 # measured length this far off its set-point
    ("divergence_cycles", I8),
    ("disagree_rel", F8),                 # load cell and model apart by rel·t + abs
    ("disagree_abs_n", F8),
    ("disagree_cycles", I8),
    ("payload_tol_kg", F8),
    ("payload_filter_s", F8),
    ("payload_check_cycles", I8),         # the servo-on check, this many cycles in
    ("payload_cycles", I8),               # while moving: beyond twice the tolerance this long
    ("saturation_cycles", I8),
    ("oscillation_n", F8),                # a tension swing beyond this counts...
    ("oscillation_half_cycles", F8),      # ...this many half-periods within the window
    ("oscillation_filter_s", F8),
    ("oscillation_window_s", F8),
)
"""The supervision's thresholds (:mod:`robocrane.control.core.supervise`)."""

SETTINGS = record(
    ("qp", QP_PARAMS),                    # the QP's parameters, by name (core.qp.PARAMS)
    ("weights", F8, (6,)),                # the QP's tracking weights per twist axis
    ("sense", SENSE_SETTINGS),
    ("sup", SUPERVISION_SETTINGS),
    ("fk_tol_m", F8),
    ("fk_max_residual_m", F8),
    ("fk_max_iterations", I8),
    ("max_halvings", I8),                 # step halvings the exact check tries
    ("gi", F8, (len(GI_SETTINGS),)),      # the compiled solver's settings
)
"""What the kernels are tuned with."""

MEAS = record(
    ("raw_counts", I8, (6,)),             # the counters as read
    ("last_raw", I8, (6,)),
    ("counts", I8, (6,)),                 # continuous counts since home
    ("cells", I8, (6,)),                  # load-cell A/D channels (first n_cells)
    ("lengths", F8, (6,)),                # measured cable lengths [m]
    ("lengths_prev", F8, (6,)),
    ("lspeed", F8, (6,)),                 # measured cable speeds [m/s]
    ("analog", F8, (N_CHANNELS,)),        # A/D readings [V]
    ("t_meas", F8, (6,)),                 # load-cell tensions [N] (NaN without cells)
    ("axes", F8, (6,)),                   # the operator's normalised input
    ("max_change", F8),                   # largest length change this cycle [m]
    ("force_z", F8),                      # contact force [N]
    ("drive_fault", I8),                  # a drive reports a stopping fault
)
"""What the sense stage made of the devices' readings."""

ESTIMATE = record(
    ("pose", F8, (4, 4)),                 # the estimate T_BP
    ("guess", F8, (4, 4)),                # the warm start of the next cycle
    ("fk_info", F8, (3,)),                # status, iterations, residual (core.estimate)
    ("fk_ws", F8, (FK_WORKSPACE,)),
)
"""The pose estimate."""

COMMAND = record(
    ("pose", F8, (4, 4)),                 # the verified commanded pose
    ("start", F8, (4, 4)),                # the commanded pose this cycle's step started at
    ("tool", F8, (4, 4)),                 # the tool frame X = T_PX of the command frame
    ("target", F8, (6,)),                 # what the mode asks for: (u̇, ω) in its frame
    ("shaped", F8, (6,)),                 # it jerk-limited (the shape stage)
    ("taken", F8, (6,)),                  # the twist taken, back in the frame's coordinates
    ("taken_prev", F8, (6,)),
    ("xi_des", F8, (6,)),                 # the shaped command as a twist: the QP tracks it
    ("xi", F8, (6,)),                     # the twist taken this cycle
    ("xi_prev", F8, (6,)),
    ("lengths", F8, (6,)),                # set-points: the commanded pose's cable lengths
    ("lspeed", F8, (6,)),                 # commanded cable speeds −Wᵀξ [m/s]
    ("lspeed_prev", F8, (6,)),
    ("laccel", F8, (6,)),                 # their rate [m/s²]
)
"""The commanded motion."""

QP = record(
    ("w_mat", F8, (6, 6)),                # W at the commanded pose
    ("lengths", F8, (6,)),                # cable lengths there [m]
    ("tensions", F8, (6,)),               # static tensions there [N]
    ("j_t", F8, (6, 6)),                  # their twist Jacobian
    ("attach_r", F8, (6, 3)),             # R·b_i
    ("plane_n", F8, (3,)),
    ("plane_dist", F8, (6,)),             # attachment points below the upper plane [m]
    ("t_lo_est", F8, (6,)),               # tensions the lower / upper limits act on [N]
    ("t_hi_est", F8, (6,)),
    ("t_dyn", F8, (6,)),                  # tension the accelerations may add or take [N]
    ("w_inv_m", F8, (6, 6)),              # W⁻¹·(the spatial inertia at the origin)
    ("clear_grad", F8, (MAX_CLEARANCE_ROWS, 6)),
    ("clear_d", F8, (MAX_CLEARANCE_ROWS,)),
    ("n_clear", I8),                      # clearance rows in use
    ("use_cells", I8),                    # the limits also act on the load cells
    ("h", F8, (N_VARS, N_VARS)),
    ("g", F8, (N_VARS,)),
    ("c", F8, (N_ROWS, N_VARS)),
    ("lower", F8, (N_VARS + N_ROWS,)),    # stacked bounds: variables, then rows
    ("upper", F8, (N_VARS + N_ROWS,)),
    ("x", F8, (N_VARS,)),                 # the last solution
    ("scratch", F8, (N_VARS,)),
    ("active", I8),                       # status bits of the active constraints
)
"""The QP's inputs and arrays (:mod:`robocrane.control.core.qp`)."""

CHECK = record(
    ("pose", F8, (4, 4)),                 # the checked next pose
    ("tensions", F8, (6,)),               # its exact tensions [N]
    ("fraction", F8),                     # of the QP's step taken
    ("min_margin_n", F8),
    ("limiting_cable", I8),
    ("active", I8),                       # the cycle's status bits (QP's and the check's)
)
"""The exact check's result."""

SUPERVISION = record(
    ("cycles", I8),                       # since servo-on
    ("prev_counts", I8, (6,)),
    ("prev_setpoint", F8, (6,)),
    ("stuck_acc", F8, (6,)),              # counts commanded since the last count
    ("stuck_pending", F8, (6,)),          # ... not yet confirmed by a new sample
    ("prev_seq", I8, (6,)),               # the drives' position-sample counters
    ("div_n", I8, (6,)),
    ("sat_n", I8, (6,)),
    ("slack_n", I8, (6,)),
    ("disagree_n", I8, (6,)),
    ("payload_lp", F8),                   # the payload the load cells carry, filtered [kg]
    ("payload_n", I8),
    ("osc_mean", F8, (6,)),
    ("osc_peak", F8, (6,)),
    ("osc_sign", I8, (6,)),
    ("osc_count", F8, (6,)),
    ("t_model", F8, (6,)),                # the statics at the estimate [N]
    ("w", F8, (6, 6)),                    # W at the estimate
    ("cable", I8),                        # the failed check's cable and values
    ("value_a", F8),
    ("value_b", F8),
)
"""The supervision's state."""

OUTPUT = record(
    ("counts", I8, (6,)),                 # raw counter values of the position set-points
)
"""What goes to the drives."""

WORKSPACE = record(
    ("statics", F8, (STATICS_WORKSPACE,)),
    ("check", F8, (CHECK_WORKSPACE,)),
    ("gi", F8, (GI_FLOATS,)),
    ("gi_int", I8, (GI_INTS,)),
    ("sup", F8, (SUPERVISION_WORKSPACE,)),
)
"""Scratch space of the kernels."""

STATE = record(
    ("model", MODEL), ("settings", SETTINGS), ("meas", MEAS), ("est", ESTIMATE),
    ("cmd", COMMAND), ("qp", QP), ("check", CHECK), ("sup", SUPERVISION), ("out", OUTPUT),
    ("ws", WORKSPACE),
)
"""The whole state."""


class StatePack:
    """The state (one zeroed :data:`STATE` element) and named views of it.

    ``pack.array`` is what the compiled stages take. ``pack.view("qp.c")`` is a
    writeable numpy view of a field (array fields with their declared shape; scalar
    fields as a one-element array, so that writes reach the state); ``pack.record("qp")``
    a ``numpy.void`` of a sub-record (its fields indexable by name).
    """

    def __init__(self) -> None:
        self.array = np.zeros(1, STATE)

    def view(self, path: str, value: Any = None) -> NDArray[Any]:
        """The field at ``path`` (``"record.field"``), set to ``value`` when given."""
        v: Any = self.array
        for part in path.split("."):
            v = v[part]
        out = v[0] if v.ndim > 1 else v
        if value is not None:
            out[...] = value
        return out

    def record(self, name: str) -> Any:
        """The sub-record ``name`` (e.g. ``"qp"``) as a ``numpy.void`` sharing memory."""
        return self.array[name][0]


__all__ = ["STATE", "StatePack", "record"]
