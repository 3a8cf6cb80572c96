"""Supervise: the sensors checked against the model every cycle (DESIGN §4, "the sensors
supervise the model").

The controller's own picture (the statics at the estimate, the set-points it sent)
is compared with what the load cells, the encoders and the drives report; a check
that fails for its debounce time latches a named fault, and the controller stops all
six winches together. The checks, with their codes:

===================  ===============================================================
code                 when
===================  ===============================================================
``OVER_TENSION``     a load cell reads above the cable's rating ``t_max`` (at once)
``SLACK``            a load cell reads below ``slack_n`` while the model expects a
                     taut cable: a broken or slack cable
``STUCK``            a cable's set-point moved on by ``stuck_counts`` encoder counts
                     (net, in one direction, away from the measured length: catching up
                     with a drum that ran ahead does not count) without its encoder
                     counting once in a new position sample (a late bus frame is no
                     evidence: ``DriveStatus.feedback_seq``), while its load cell is
                     ``stuck_tension_n`` off the model's tension (the drum turned
                     unseen: a stuck or slipping roller, not a drum that
                     friction holds for a few counts); without that evidence (no load
                     cells), ``stuck_counts_blind``
``DIVERGENCE``       a cable's measured length is ``divergence_m`` off its set-point
``DISAGREE``         a load cell and the model's tension at the estimate disagree by
                     more than ``rel·t + abs``
``PAYLOAD``          the load cells carry another payload than the controller was
                     told (at servo-on, and filtered while moving)
``SATURATION``       a drive's torque stays at its limit
``OSCILLATION``      a cable's tension swings by more than ``oscillation_n`` for
                     ``oscillation_half_cycles`` half-periods (a sustained oscillation)
===================  ===============================================================

The model's tensions are the statics at the pose estimate with the measured contact
force on the force-sensor plate. The load-cell checks run when the profile has load
cells; the encoder and set-point checks on the set-point path; all of them only while
the platform is under control.
"""

from __future__ import annotations

import math

from robocrane._jit import kernel
from robocrane._kernels import gravity_into, solve6, structure_into
from robocrane.control.views import view2d

SUP_OK = 0
SUP_OVER_TENSION = 1
SUP_SLACK = 2
SUP_STUCK = 3
SUP_DIVERGENCE = 4
SUP_DISAGREE = 5
SUP_PAYLOAD = 6
SUP_SATURATION = 7
SUP_OSCILLATION = 8

SUPERVISION_WORKSPACE = 60
"""float64 entries of the stage's workspace."""


@kernel(error_model="python")
def model_tensions(model, meas, est, sup, ws):  # pragma: no cover - compiled
    """The statics' tensions at the estimate, with the measured contact force on the
    sensor plate (``-Fz`` along platform Z at the plate), into ``sup.t_model``; returns
    whether W is regular there. ``sup.w`` receives W."""
    pose = est.pose
    w = sup.w
    lengths = ws[0:6]
    wext = ws[6:12]
    rhs = ws[12:18]
    structure_into(pose, model.base_points, model.platform_points, w, lengths)
    gravity_into(pose, model.gravity, model.masses, model.coms, wext)
    fz = meas.force_z
    fx = -fz * pose[0, 2]
    fy = -fz * pose[1, 2]
    fzz = -fz * pose[2, 2]
    px = pose[0, 0] * model.plate[0] + pose[0, 1] * model.plate[1] + pose[0, 2] * model.plate[2]
    py = pose[1, 0] * model.plate[0] + pose[1, 1] * model.plate[1] + pose[1, 2] * model.plate[2]
    pz = pose[2, 0] * model.plate[0] + pose[2, 1] * model.plate[1] + pose[2, 2] * model.plate[2]
    rhs[0] = -(wext[0] + model.extra[0] + fx)
    rhs[1] = -(wext[1] + model.extra[1] + fy)
    rhs[2] = -(wext[2] + model.extra[2] + fzz)
    rhs[3] = -(wext[3] + model.extra[3] + py * fzz - pz * fy)
    rhs[4] = -(wext[4] + model.extra[4] + pz * fx - px * fzz)
    rhs[5] = -(wext[5] + model.extra[5] + px * fy - py * fx)
    work = view2d(ws, 18, 6, 7)
    return solve6(w, rhs, sup.t_model, work)


@kernel(error_model="python")
def _fail(sup, code, cable, a, b):  # pragma: no cover - compiled
    sup.cable = cable
    sup.value_a = a
    sup.value_b = b
    return code


@kernel(error_model="python")
def supervise_into(model, p, meas, est, cmd, sup, ws, saturated, feedback_seq, setpoint,
                   drives_follow):  # pragma: no cover - compiled
    """One cycle of the checks (module docstring); returns the first failed check's
    code (``SUP_*``) with ``sup.cable`` and ``sup.value_a``/``value_b`` for the message,
    or ``SUP_OK``. ``saturated``: the drives' torque-at-limit flags; ``setpoint``: the
    set-point path is active (not the torque path); ``drives_follow``: the drives' own
    loops follow the set-points (position or velocity output — the stuck-encoder
    check; under the controller's own torque output winch friction may hold a drum
    while its set-point creeps); ``feedback_seq``: each drive's count of position
    samples received (a count that did not move is news only in a new sample: a
    late bus frame is not a stuck encoder)."""
    dt = p.dt_s
    sup.cycles += 1
    cells = p.n_cells == 6
    regular = cells and model_tensions(model, meas, est, sup, ws)
    # -- the encoders against the set-points ------------------------------------------
    for i in range(6):
        # (signed: a set-point that dithers about one count at a limit moves nowhere)
        moved = (cmd.lengths[i] - sup.prev_setpoint[i]) * model.counts_per_m[i]
        sup.prev_setpoint[i] = cmd.lengths[i]
        gap = cmd.lengths[i] - meas.lengths[i]
        fresh = feedback_seq[i] < 0 or feedback_seq[i] != sup.prev_seq[i]
        sup.prev_seq[i] = feedback_seq[i]
        if meas.counts[i] != sup.prev_counts[i] or not (setpoint and drives_follow):
            sup.stuck_acc[i] = 0.0
            sup.stuck_pending[i] = 0.0
        else:
            if gap * moved > 0.0:
                # the set-point moving away from the still count (one catching up with
                # a drum that ran ahead of it is no sign of a stuck encoder)
                sup.stuck_pending[i] += moved
            if fresh:  # a new sample with the same count: the motion went unseen
                sup.stuck_acc[i] += sup.stuck_pending[i]
                sup.stuck_pending[i] = 0.0
        sup.prev_counts[i] = meas.counts[i]
        off = abs(cmd.lengths[i] - meas.lengths[i])
        sup.div_n[i] = sup.div_n[i] + 1 if setpoint and off > p.divergence_m else 0
        sup.sat_n[i] = sup.sat_n[i] + 1 if saturated[i] else 0
    for i in range(6):
        acc = abs(sup.stuck_acc[i])
        if acc >= p.stuck_counts or acc >= p.stuck_counts_blind:
            # the drum turned though its encoder did not count: the cable's real length,
            # and so its tension, left the model's
            unseen = regular and abs(meas.t_meas[i] - sup.t_model[i]) > p.stuck_tension_n
            if (unseen and acc >= p.stuck_counts) or acc >= p.stuck_counts_blind:
                return _fail(sup, SUP_STUCK, i, acc, 0.0)
    for i in range(6):
        if sup.div_n[i] >= p.divergence_cycles:
            return _fail(sup, SUP_DIVERGENCE, i, cmd.lengths[i] - meas.lengths[i], 0.0)
    for i in range(6):
        if sup.sat_n[i] >= p.saturation_cycles:
            return _fail(sup, SUP_SATURATION, i, sup.sat_n[i] * dt, 0.0)
    if not cells:
        return SUP_OK
    # -- the load cells against the rating and the model ---------------------------------
    t = meas.t_meas
    for i in range(6):
        if t[i] > model.t_max_n:
            return _fail(sup, SUP_OVER_TENSION, i, t[i], model.t_max_n)
    tm = sup.t_model
    for i in range(6):
        taut = regular and tm[i] >= p.slack_expect_n
        sup.slack_n[i] = sup.slack_n[i] + 1 if taut and t[i] < p.slack_n else 0
        off = abs(t[i] - tm[i])
        bad = regular and setpoint and off > p.disagree_rel * abs(tm[i]) + p.disagree_abs_n
        sup.disagree_n[i] = sup.disagree_n[i] + 1 if bad else 0
    for i in range(6):
        if sup.slack_n[i] >= p.slack_cycles:
            return _fail(sup, SUP_SLACK, i, t[i], tm[i])
    for i in range(6):
        if sup.disagree_n[i] >= p.disagree_cycles:
            return _fail(sup, SUP_DISAGREE, i, t[i], tm[i])
    # the payload the cells carry: the cables' force and the contact force against gravity
    g2 = 0.0
    f_up = 0.0
    for r in range(3):
        g2 += model.gravity[r] * model.gravity[r]
    g = math.sqrt(g2)
    if g > 0.0:
        pose = est.pose
        for r in range(3):
            fc = 0.0
            for i in range(6):
                fc += sup.w[r, i] * t[i]
            fc += -meas.force_z * pose[r, 2]
            f_up -= fc * model.gravity[r] / g
        carried = f_up / g - model.masses[0]
        a = dt / (p.payload_filter_s + dt)
        if sup.cycles <= 1:
            sup.payload_lp = carried
        else:
            sup.payload_lp += a * (carried - sup.payload_lp)
        told = model.masses[1]
        gap = abs(sup.payload_lp - told)
        if sup.cycles == p.payload_check_cycles and gap > p.payload_tol_kg:
            return _fail(sup, SUP_PAYLOAD, -1, sup.payload_lp, told)
        sup.payload_n = sup.payload_n + 1 if gap > 2.0 * p.payload_tol_kg else 0
        if sup.payload_n >= p.payload_cycles:
            return _fail(sup, SUP_PAYLOAD, -1, sup.payload_lp, told)
    # sustained oscillation: half-periods of the tension's swing about its slow mean
    a = dt / (p.oscillation_filter_s + dt)
    decay = math.exp(-dt / p.oscillation_window_s)
    for i in range(6):
        if sup.cycles <= 1:
            sup.osc_mean[i] = t[i]
        sup.osc_mean[i] += a * (t[i] - sup.osc_mean[i])
        x = t[i] - sup.osc_mean[i]
        sign = 1 if x > 0.0 else -1
        if abs(x) > sup.osc_peak[i]:
            sup.osc_peak[i] = abs(x)
        if sign != sup.osc_sign[i]:
            if sup.osc_peak[i] > p.oscillation_n:
                sup.osc_count[i] += 1.0
            sup.osc_peak[i] = 0.0
            sup.osc_sign[i] = sign
        sup.osc_count[i] *= decay
        if sup.osc_count[i] >= p.oscillation_half_cycles:
            return _fail(sup, SUP_OSCILLATION, i, p.oscillation_n, 0.0)
    return SUP_OK


@kernel(error_model="python")
def supervise_stage(state, saturated, feedback_seq, setpoint,
                    drives_follow):  # pragma: no cover
    """:func:`supervise_into` on the packed state."""
    s = state[0]
    return supervise_into(s.model, s.settings.sup, s.meas, s.est, s.cmd, s.sup, s.ws.sup,
                          saturated, feedback_seq, setpoint, drives_follow)


@kernel(error_model="python")
def reset_tracking(state):  # pragma: no cover - compiled
    """The set-points start afresh (servo on, back from the torque path): the encoders'
    and set-points' last values the current ones, their counters empty."""
    s = state[0]
    sup = s.sup
    for i in range(6):
        sup.prev_counts[i] = s.meas.counts[i]
        sup.prev_setpoint[i] = s.cmd.lengths[i]
        sup.stuck_acc[i] = 0.0
        sup.stuck_pending[i] = 0.0
        sup.div_n[i] = 0


@kernel(error_model="python")
def reset_supervision(state):  # pragma: no cover - compiled
    """Start the checks afresh (servo on): :func:`reset_tracking` and every counter
    empty."""
    reset_tracking(state)
    s = state[0]
    sup = s.sup
    sup.cycles = 0
    sup.payload_n = 0
    for i in range(6):
        sup.sat_n[i] = 0
        sup.slack_n[i] = 0
        sup.disagree_n[i] = 0
        sup.osc_count[i] = 0.0
        sup.osc_peak[i] = 0.0
        sup.osc_sign[i] = 0


def describe(code: int, cable: int, a: float, b: float) -> str:
    """The fault reason of a failed check (cables and drives numbered 1..6)."""
    n = cable + 1
    if code == SUP_OVER_TENSION:
        return f"over-tension: cable {n}'s load cell reads {a:.0f} N, above its rating {b:.0f} N"
    if code == SUP_SLACK:
        return (f"cable {n} slack or broken: its load cell reads {a:.0f} N while the model "
                f"expects {b:.0f} N")
    if code == SUP_STUCK:
        return (f"cable {n}'s encoder is not counting: its set-point moved {a:.0f} counts "
                "without a count (stuck or slipping roller)")
    if code == SUP_DIVERGENCE:
        return f"cable {n} does not follow its set-point: {a * 1000:+.1f} mm off"
    if code == SUP_DISAGREE:
        return (f"cable {n}'s tension disagrees with the model: load cell {a:.0f} N, model "
                f"{b:.0f} N")
    if code == SUP_PAYLOAD:
        return (f"payload disagrees with the load cells: they carry {a:.0f} kg, the controller "
                f"was told {b:.0f} kg")
    if code == SUP_SATURATION:
        return f"drive {n}'s torque stayed at its limit for {a * 1000:.0f} ms"
    if code == SUP_OSCILLATION:
        return f"sustained oscillation of cable {n}'s tension (swings beyond ±{a:.0f} N)"
    return f"supervision fault {code}"
