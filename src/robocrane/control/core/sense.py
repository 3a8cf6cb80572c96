"""Sense: encoder counts → cable lengths and speeds, the A/D → contact force and load-cell
tensions, the operator's axes, and the plausibility checks (DESIGN §4, step 1).

The encoders count from the home pose (``counts = counts_per_m·(L − L_home)``) on
counters of ``counter_bits`` bits that wrap: :func:`unwrap_lengths` accumulates the
shortest signed difference each cycle. The contact force is the leaf spring's
deflection times its stiffness, ``F = (V − offset)/scale·k``; a load cell reads
``V = offset + scale·t``.
"""

from __future__ import annotations

import math

import numpy as np

from robocrane._jit import kernel

SENSE_OK = 0
SENSE_JUMP = 1
"""A cable length changed by more than ``encoder_jump_m`` in one cycle (or is not finite)."""
SENSE_FORCE = 2
"""The contact-force reading is out of range or not finite."""
SENSE_AXES = 4
"""The operator input is not finite."""
SENSE_CELLS = 5
"""A load-cell reading is not finite."""


@kernel(error_model="python")
def unwrap_lengths(raw, last_raw, total, bits, cpm, home_lengths, lengths, lengths_prev,
                   lspeed, dt):  # pragma: no cover - compiled
    """Encoder stage: raw wrapping counters → continuous counts → lengths and speeds.

    ``total`` (int64) accumulates the shortest signed differences modulo
    ``2**bits``; lengths are ``home + total / counts_per_m``. Returns the
    largest length change of this cycle [m] (the encoder-jump check).
    """
    mask = (1 << bits) - 1 if bits < 64 else -1
    half = 1 << (bits - 1) if bits < 64 else 0
    worst = 0.0
    for i in range(6):
        if bits < 64:
            d = (raw[i] - last_raw[i]) & mask
            if d >= half:
                d -= 1 << bits
        else:
            d = raw[i] - last_raw[i]
        last_raw[i] = raw[i]
        total[i] += d
        length = home_lengths[i] + total[i] / cpm[i]
        change = length - lengths_prev[i]
        if abs(change) > worst or not math.isfinite(change):
            worst = abs(change) if math.isfinite(change) else math.inf
        lengths[i] = length
        lspeed[i] = change / dt
        lengths_prev[i] = length
    return worst


@kernel(error_model="python")
def analog_sense(volts, force_channel, offset_v, scale_v_per_m, stiffness_n_m, cells,
                 cell_offset_v, cell_scale_v_per_n, t_meas):  # pragma: no cover - compiled
    """A/D stage: the contact force [N] (``force_channel < 0``: none) and the load-cell
    tensions into ``t_meas`` [N]. Returns the force."""
    fz = 0.0
    if force_channel >= 0:
        fz = (volts[force_channel] - offset_v) / scale_v_per_m * stiffness_n_m
    for i in range(cells.shape[0]):
        t_meas[i] = (volts[cells[i]] - cell_offset_v) / cell_scale_v_per_n
    return fz


@kernel(error_model="python")
def sense_into(model, p, meas, fault_flags, axes_in):  # pragma: no cover - compiled
    """The sense stage's arithmetic: :func:`unwrap_lengths`, :func:`analog_sense` (when
    ``p.has_analog``), the operator axes copied into ``meas.axes``, and the plausibility
    checks in the controller's order.

    Args:
        model: the model record; p: the sense settings record; meas: the measurement
            record (written); fault_flags: (6,) the drives' fault bits; axes_in: (6,) the
            operator device's axes.

    Sets ``meas.max_change`` (largest length change [m]), ``meas.force_z`` [N] and
    ``meas.drive_fault`` (any stopping drive fault: for the caller to weigh against the
    mode). Returns the first failed check (``SENSE_JUMP``, ``SENSE_FORCE``,
    ``SENSE_AXES``, ``SENSE_CELLS``) or ``SENSE_OK``.
    """
    jump = unwrap_lengths(meas.raw_counts, meas.last_raw, meas.counts, model.counter_bits,
                          model.counts_per_m, model.home_lengths, meas.lengths,
                          meas.lengths_prev, meas.lspeed, p.dt_s)
    cells = meas.cells[:p.n_cells]
    fz = 0.0
    if p.has_analog != 0:
        fz = analog_sense(meas.analog, p.force_channel, p.force_offset_v, p.force_scale_v_per_m,
                          p.force_stiffness_n_m, cells, p.cell_offset_v, p.cell_scale_v_per_n,
                          meas.t_meas)
    mask = p.stopping_fault_mask
    drive = 0
    for i in range(fault_flags.shape[0]):
        if fault_flags[i] & mask:
            drive = 1
    axes_ok = True
    for i in range(6):
        v = axes_in[i]
        meas.axes[i] = v
        if not math.isfinite(v):
            axes_ok = False
    cells_ok = True
    for i in range(cells.shape[0]):
        if not math.isfinite(meas.t_meas[i]):
            cells_ok = False
    meas.max_change = jump
    meas.force_z = fz
    meas.drive_fault = drive
    if not math.isfinite(jump) or jump > p.encoder_jump_m:
        return SENSE_JUMP
    if not (math.isfinite(fz) and abs(fz) < p.force_range_n):
        return SENSE_FORCE
    if not axes_ok:
        return SENSE_AXES
    if not cells_ok:
        return SENSE_CELLS
    return SENSE_OK


@kernel(error_model="python")
def sense_stage(state, fault_flags, axes_in):  # pragma: no cover - compiled
    """:func:`sense_into` on the packed state (``meas.raw_counts`` and ``meas.analog``
    already read from the devices)."""
    s = state[0]
    return sense_into(s.model, s.settings.sense, s.meas, fault_flags, axes_in)


def unwrap_reference(raw: np.ndarray, last_raw: np.ndarray, total: np.ndarray, bits: int,
                     cpm: np.ndarray, home_lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`unwrap_lengths` in numpy (no state written): ``(new total counts, lengths)``."""
    if bits >= 64:
        d = raw.astype(np.int64) - last_raw
    else:
        d = (raw.astype(np.int64) - last_raw) & ((1 << bits) - 1)
        d = np.where(d >= 1 << (bits - 1), d - (1 << bits), d)
    new_total = total + d
    return new_total, home_lengths + new_total / cpm
