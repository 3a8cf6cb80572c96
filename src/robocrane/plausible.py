"""What a crane of this kind could have: the plausible range of every number a file holds.

The type and finiteness of a value say nothing about whether a crane could have it: a
platform of 1e300 kg, a gravity pointing up or a watchdog of 1e300 s are numbers, and
each of them passed the loaders once. Every quantity a model, a hardware profile, a
scenario, a study or a solver profile holds has one entry here, keyed by its dotted
field with the array indices left out (``obstacles.center_m`` for every obstacle). The
bounds are generous — what *any* crane of the NIST Robot Crane's kind could have, from a
desk-top model to a stadium-sized one, not what the shipped models have — so a value
outside them is a typo, a unit mistake or an attack, never a design:

* lengths of the structure up to 1 km (the largest cable-suspended parallel robots span
  a few hundred metres), masses up to 100 t, cable tensions up to 10 MN;
* speeds up to 20 m/s, times (timeouts, windows, durations) bounded so that no watchdog
  can be switched off by a number;
* angles within ±2π, normalised inputs within ±1.

:class:`robocrane.config.Table` consults the table given to it (``ranges=``) for every
number, integer and array it hands out, so a loader states no ranges of its own; the
error names the file, the field, the value and the range. ``models/README.md`` and
``hw/README.md`` state the same ranges beside each field (a test holds them together),
and the bad-input audit (``examples/bad_input/audit.py``) judges a mutated file that
loads against this table.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Range:
    """A closed (or half-open at the low end) interval of plausible values.

    Attributes:
        lo, hi: the bounds, in the field's unit.
        unit: the unit as written in messages (``"kg"``, ``"m"``, ``""``).
        lo_open: the low bound itself is excluded (``(0, hi]``: "positive").
    """

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False

    def contains(self, x: float) -> bool:
        """Whether ``x`` is finite and inside the range."""
        if not math.isfinite(x):
            return False
        return (x > self.lo if self.lo_open else x >= self.lo) and x <= self.hi

    def text(self) -> str:
        """The range as written in messages and the READMEs: ``(0, 1e+05] kg``."""
        left = "(" if self.lo_open else "["
        return f"{left}{_num(self.lo)}, {_num(self.hi)}]" + (f" {self.unit}" if self.unit else "")

    def problem(self, x: float) -> str:
        """The message for a value outside the range."""
        unit = f" {self.unit}" if self.unit else ""
        return f"{_num(x)}{unit} is outside the plausible range {self.text()}"


def _num(x: float) -> str:
    if x == math.pi:
        return "π"
    if x == 2.0 * math.pi:
        return "2π"
    if x == -2.0 * math.pi:
        return "-2π"
    return f"{x:g}"


Spec = Range | tuple[Range, ...]
"""One range for every entry, or one per entry of the last axis (a pose: xyz, then rpy)."""
Ranges = Mapping[str, Spec]

# -- the building blocks -----------------------------------------------------------------
MAX_STRUCTURE_M = 1000.0
"""The largest length of a crane's structure (sides, drops, points, obstacles) [m]."""
MAX_BODY_M = 100.0
"""The largest offset on the platform (centres of mass, tools, the sensor plate) [m]."""
MAX_MASS_KG = 1e5
"""The heaviest platform or payload [kg] (100 t)."""
MAX_TENSION_N = 1e7
"""The largest cable tension [N] (10 MN)."""
MAX_INERTIA = 1e9
"""The largest moment of inertia of a platform or payload [kg·m²]."""
MAX_TIMEOUT_S = 2.0
"""The longest stale-input or heartbeat watchdog [s]: a crane at 0.1 m/s moves 0.2 m
in it; anything longer is a watchdog switched off."""
MAX_RUN_S = 3600.0
"""The longest scripted run, window or study time [s]."""
MAX_GRAVITY = 30.0
"""The strongest gravity [m/s²] (three times the Earth's)."""
MIN_GRAVITY = 0.1
"""The weakest gravity [m/s²] (below a tenth of the Moon's, a small asteroid's)."""
GRAVITY_TILT_DEG = 15.0
"""How far gravity may lean from +Z, the conventions' down, unless a model says
``gravity_any_direction = true`` [degrees]."""
TWO_PI = 2.0 * math.pi

STRUCT = Range(-MAX_STRUCTURE_M, MAX_STRUCTURE_M, "m")
STRUCT_POS = Range(0.0, MAX_STRUCTURE_M, "m", lo_open=True)
BODY = Range(-MAX_BODY_M, MAX_BODY_M, "m")
ANGLE = Range(-TWO_PI, TWO_PI, "rad")
POSE = (STRUCT, STRUCT, STRUCT, ANGLE, ANGLE, ANGLE)
BODY_POSE = (BODY, BODY, BODY, ANGLE, ANGLE, ANGLE)
MASS = Range(0.0, MAX_MASS_KG, "kg")
TENSION = Range(0.0, MAX_TENSION_N, "N")
TENSION_POS = Range(0.0, MAX_TENSION_N, "N", lo_open=True)
SIGNED_TENSION = Range(-MAX_TENSION_N, MAX_TENSION_N, "N")
MOMENT = Range(-MAX_TENSION_N * MAX_STRUCTURE_M, MAX_TENSION_N * MAX_STRUCTURE_M, "N·m")
WRENCH = (SIGNED_TENSION, SIGNED_TENSION, SIGNED_TENSION, MOMENT, MOMENT, MOMENT)
VOLTS = Range(-100.0, 100.0, "V")
RUN_TIME = Range(0.0, MAX_RUN_S, "s")
RUN_TIME_POS = Range(0.0, MAX_RUN_S, "s", lo_open=True)
TOL_M = Range(0.0, 10.0, "m", lo_open=True)
TOL_RAD = Range(0.0, math.pi, "rad", lo_open=True)
SEED = Range(0, 1e18)
GRAVITY = Range(-MAX_GRAVITY, MAX_GRAVITY, "m/s²")

# -- crane and joystick models (models/README.md) ------------------------------------------
MODEL: Ranges = {
    "gravity_m_s2": GRAVITY,
    "geometry.upper_half_side_m": Range(1e-3, MAX_STRUCTURE_M, "m"),
    "geometry.platform_half_side_m": Range(1e-3, MAX_STRUCTURE_M, "m"),
    "geometry.home_drop_m": Range(1e-3, MAX_STRUCTURE_M, "m"),
    "geometry.exit_offset_m": Range(0.0, MAX_STRUCTURE_M, "m"),
    "geometry.base_points_m": STRUCT,
    "geometry.platform_points_m": STRUCT,
    "geometry.home_pose_xyzrpy": POSE,
    "platform.mass_kg": Range(1e-3, MAX_MASS_KG, "kg"),
    "platform.com_m": BODY,
    "platform.inertia_kg_m2": Range(0.0, MAX_INERTIA, "kg·m²", lo_open=True),
    "payload.mass_kg": MASS,
    "payload.max_mass_kg": MASS,
    "payload.com_m": BODY,
    "payload.inertia_kg_m2": Range(0.0, MAX_INERTIA, "kg·m²"),
    "tools.xyzrpy": BODY_POSE,
    "cables.t_min_n": TENSION,
    "cables.t_max_n": TENSION_POS,
    "cables.ea_n": Range(100.0, 1e10, "N"),
    "cables.linear_mass_kg_m": Range(0.0, 100.0, "kg/m"),
    "cables.damping_ratio": Range(0.0, 10.0),
    "winches.drum_radius_m": Range(1e-3, 10.0, "m"),
    "winches.gear_ratio": Range(1e-2, 1e4),
    "winches.torque_limit_nm": Range(1e-3, 1e6, "N·m"),
    "winches.inertia_kg_m2": Range(1e-7, 1e4, "kg·m²"),
    "winches.coulomb_friction_nm": Range(0.0, 1e5, "N·m"),
    "winches.viscous_friction_nm_s": Range(0.0, 1e5, "N·m·s"),
    "encoders.counts_per_m": Range(-1e9, 1e9, "counts/m"),
    "encoders.counter_bits": Range(8, 64),
    "limits.cable_speed_m_s": Range(0.0, 20.0, "m/s", lo_open=True),
    "limits.cable_accel_m_s2": Range(0.0, 100.0, "m/s²", lo_open=True),
    "limits.cable_jerk_m_s3": Range(0.0, 1e4, "m/s³", lo_open=True),
    "limits.platform_speed_m_s": Range(0.0, 20.0, "m/s", lo_open=True),
    "limits.platform_angular_speed_rad_s": Range(0.0, 10.0, "rad/s", lo_open=True),
    "limits.platform_accel_m_s2": Range(0.0, 100.0, "m/s²", lo_open=True),
    "limits.platform_angular_accel_rad_s2": Range(0.0, 100.0, "rad/s²", lo_open=True),
    "limits.platform_jerk_m_s3": Range(0.0, 1e4, "m/s³", lo_open=True),
    "limits.platform_angular_jerk_rad_s3": Range(0.0, 1e4, "rad/s³", lo_open=True),
    "force_sensor.stiffness_n_m": Range(1.0, 1e9, "N/m"),
    "force_sensor.scale_v_per_m": Range(0.0, 1e6, "V/m", lo_open=True),
    "force_sensor.offset_v": VOLTS,
    "force_sensor.max_deflection_m": Range(0.0, 1.0, "m", lo_open=True),
    "force_sensor.position_m": BODY,
    "force_sensor.plate_half_size_m": Range(1e-3, MAX_BODY_M, "m"),
    "safety.min_plane_distance_m": Range(0.0, MAX_STRUCTURE_M, "m"),
    "safety.tension_margin_n": TENSION,
    "obstacles.center_m": STRUCT,
    "obstacles.rpy_rad": ANGLE,
    "obstacles.size_m": Range(1e-3, 2.0 * MAX_STRUCTURE_M, "m"),
    "obstacles.radius_m": Range(1e-3, MAX_STRUCTURE_M, "m"),
    "obstacles.length_m": Range(1e-3, 2.0 * MAX_STRUCTURE_M, "m"),
    # the joystick
    "legs.min_length_m": Range(1e-4, 10.0, "m"),
    "legs.max_length_m": Range(1e-4, 10.0, "m"),
    "potentiometers.volts_per_m": Range(0.0, 1e6, "V/m", lo_open=True),
    "potentiometers.offset_v": VOLTS,
    "input.full_scale_m": Range(0.0, 1.0, "m", lo_open=True),
    "input.full_scale_rad": Range(0.0, math.pi, "rad", lo_open=True),
}

# -- hardware profiles (hw/README.md) -------------------------------------------------------
HW: Ranges = {
    "control.period_s": Range(1e-4, 0.1, "s"),
    "drives.following_error_limit_m": Range(0.0, 1.0, "m", lo_open=True),
    "drives.node_ids": Range(1, 127),
    "drives.bitrate": Range(10_000, 1_000_000, "bit/s"),
    "drives.units_per_count": Range(0.0, 1e6, lo_open=True),
    "drives.sync_period_s": Range(1e-4, 0.1, "s"),
    "drives.master_node_id": Range(1, 127),
    "drives.master_heartbeat_s": Range(0.01, 1.0, "s"),
    "drives.master_timeout_s": Range(0.05, 10.0, "s"),
    "drives.software_limits_m": Range(0.0, MAX_STRUCTURE_M, "m", lo_open=True),
    "reference.tolerance_m": Range(0.0, 1.0, "m", lo_open=True),
    "estop.input_bit": Range(0, 31),
    "torque.rated_torque_nm": Range(0.0, 1e6, "N·m", lo_open=True),
    "analog.range_v": Range(0.0, 100.0, "V", lo_open=True),
    "analog.force_sensor_channel": Range(0, 15),
    "analog.load_cell_channels": Range(0, 15),
    "analog.joystick_channels": Range(0, 15),
    "analog.load_cell_scale_v_per_n": Range(0.0, 1.0, "V/N", lo_open=True),
    "analog.load_cell_offset_v": VOLTS,
    "analog.node_id": Range(1, 127),
    "analog.volts_per_unit": Range(0.0, 1.0, "V", lo_open=True),
    "operator.baudrate": Range(300, 115_200, "bit/s"),
    "operator.dead_zone": Range(0.0, 1.0),
    "operator.full_scale": Range(0.0, 1e6, lo_open=True),
    "operator.signs": Range(-1.0, 1.0),
    "operator.scales": Range(0.0, 1e3),
    "timeouts.operator_timeout_s": Range(0.0, MAX_TIMEOUT_S, "s", lo_open=True),
    "timeouts.heartbeat_s": Range(0.0, MAX_TIMEOUT_S, "s", lo_open=True),
    "sim.physics_dt_s": Range(1e-5, 0.002, "s"),
    "sim.board_dt_s": Range(1e-5, 0.002, "s"),
    "sim.seed": SEED,
    "sim.encoder_noise_counts": Range(0.0, 1000.0, "counts"),
    "sim.analog_noise_v": Range(0.0, 1.0, "V"),
    "sim.servo_bandwidth_hz": Range(0.5, 100.0, "Hz"),
    "sim.platform_damping": (Range(0.0, 1e6, "N·s/m"), Range(0.0, 1e6, "N·m·s/rad")),
    "calibration.coulomb_nm": Range(0.0, 1e5, "N·m"),
    "calibration.viscous_nm_s": Range(0.0, 1e5, "N·m·s"),
}

# -- scenario files (robocrane.apps.scenario) --------------------------------------------
SCENARIO: Ranges = {
    "duration_s": RUN_TIME_POS,
    "payload_mass_kg": MASS,
    "payload_com_m": BODY,
    "seed": SEED,
    "start_xyzrpy": POSE,
    "events.t_s": RUN_TIME,
    "events.input": Range(-1.0, 1.0),
    "events.wrench": WRENCH,
    "events.fault": Range(-(2**31), 2**31),
    "events.clear_fault": Range(0, 15),
    "expect.min_margin_n": SIGNED_TENSION,
    "expect.final_pose.xyzrpy": POSE,
    "expect.final_pose.tol_m": TOL_M,
    "expect.final_pose.tol_rad": TOL_RAD,
    "expect.tracking.from_s": RUN_TIME,
    "expect.tracking.to_s": RUN_TIME,
    "expect.tracking.max_error_m": TOL_M,
    "expect.tracking.max_error_rad": TOL_RAD,
    "expect.tool_point.from_s": RUN_TIME,
    "expect.tool_point.to_s": RUN_TIME,
    "expect.tool_point.tol_m": TOL_M,
    "expect.contact_force.from_s": RUN_TIME,
    "expect.contact_force.to_s": RUN_TIME,
    "expect.contact_force.at_s": RUN_TIME,
    "expect.contact_force.value_n": SIGNED_TENSION,
    "expect.contact_force.tol_n": TENSION_POS,
    "expect.contact_force.tol_pct": Range(0.0, 100.0, "%", lo_open=True),
    "expect.fault.within_s": RUN_TIME_POS,
    "expect.fault.max_motion_after_m": Range(0.0, MAX_STRUCTURE_M, "m", lo_open=True),
    "expect.fault.max_tension_after_n": TENSION_POS,
    "expect.golden.tolerance": Range(0.0, MAX_TENSION_N),
}

# -- study files (robocrane.studies.spec) -------------------------------------------------
STUDY: Ranges = {
    "grid.x_m": STRUCT,
    "grid.y_m": STRUCT,
    "grid.z_m": STRUCT,
    "grid.rx_rad": ANGLE,
    "grid.ry_rad": ANGLE,
    "grid.rz_rad": ANGLE,
    "grid.cells": Range(1, 100_000),
    "orientations.rpy_rad": ANGLE,
    "positions.xyz_m": STRUCT,
    "payload.mass_kg": MASS,
    "payload.com_m": BODY,
    "payload.wrench": WRENCH,
    "design.upper_half_side_m": MODEL["geometry.upper_half_side_m"],
    "design.platform_half_side_m": MODEL["geometry.platform_half_side_m"],
    "design.home_drop_m": MODEL["geometry.home_drop_m"],
    "design.exit_offset_m": MODEL["geometry.exit_offset_m"],
    "design.top": Range(1, 1000),
    "output.max_plots": Range(0, 1000),
}

# -- QP solver profiles (solvers/README.md) -----------------------------------------------
_TOL = Range(0.0, 1.0)
_ITER = Range(1, 10_000_000)
SOLVER: Ranges = {
    **{f"settings.{k}": _TOL for k in (
        "primal_tol", "dependency_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol",
        "cycle_tol", "eps_prox", "eta_prox", "rel_subopt", "abs_subopt", "sing_tol",
        "refactor_tol", "eps_abs", "eps_rel", "eps_prim_inf", "eps_dual_inf",
        "eps_duality_gap_abs", "eps_duality_gap_rel")},
    **{f"settings.{k}": _ITER for k in ("iter_limit", "max_iter", "max_iter_in")},
    "settings.rho_soft": Range(0.0, 1e6),
    "settings.polish_refine_iter": Range(0, 1000),
    "settings.rho": Range(1e-9, 1e6, lo_open=False),
    "settings.sigma": Range(1e-12, 1e3),
    "settings.alpha": Range(0.0, 2.0, lo_open=True),
    "settings.scaling": Range(0, 100),
    "settings.adaptive_rho": Range(0, 1),
    "settings.check_termination": Range(0, 100_000),
}

_INDEX = re.compile(r"\[\d+\]")


def generic(field: str) -> str:
    """A dotted field with its array indices left out: ``obstacles[2].center_m`` →
    ``obstacles.center_m``."""
    return _INDEX.sub("", field)


def lookup(ranges: Ranges | None, field: str) -> Spec | None:
    """The range of ``field`` (dotted, indices allowed), or None when the table has none.

    A table entry may also name a whole sub-table (``expect.golden.tolerance``): the
    longest prefix that has an entry applies.
    """
    if ranges is None:
        return None
    key = generic(field)
    while key:
        spec = ranges.get(key)
        if spec is not None:
            return spec
        key = key.rpartition(".")[0]
    return None


def entry_range(spec: Spec, index: int) -> Range:
    """The range of entry ``index`` of the last axis (the one range when it is one)."""
    if isinstance(spec, Range):
        return spec
    return spec[index % len(spec)]


def array_problem(spec: Spec, values: Sequence[float] | np.ndarray) -> str | None:
    """The first entry of ``values`` outside ``spec`` as a message, or None."""
    try:
        a = np.asarray(values, dtype=np.float64)
    except OverflowError:  # an integer beyond any float
        a = np.asarray([math.inf if isinstance(v, int) and abs(v) > 2**1000 else v
                        for v in np.ravel(np.asarray(values, dtype=object))], dtype=np.float64)
    if a.ndim == 0:
        r = entry_range(spec, 0)
        return None if r.contains(float(a)) else r.problem(float(a))
    width = a.shape[-1]
    flat = a.reshape(-1, width)
    for row in range(flat.shape[0]):
        for j in range(width):
            r = entry_range(spec, j)
            x = float(flat[row, j])
            if not r.contains(x):
                at = j if flat.shape[0] == 1 else f"{row}, {j}"
                return f"entry [{at}]: {r.problem(x)}"
    return None


def gravity_problem(g: Sequence[float] | np.ndarray, any_direction: bool = False,
                    down: Sequence[float] | np.ndarray = (0.0, 0.0, 1.0)) -> str | None:
    """What is implausible about a gravity vector in {B}, or None.

    Its magnitude must lie in [:data:`MIN_GRAVITY`, :data:`MAX_GRAVITY`]; it must lean
    at most :data:`GRAVITY_TILT_DEG` from +Z (the conventions' down) unless
    ``any_direction``, and even then pull the platform away from the exit plane (a
    positive component along ``down``, the plane's normal towards the platform), or
    the cables could not hold it.
    """
    v = np.asarray(g, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        return "must be 3 finite numbers"
    with np.errstate(over="ignore"):
        norm = float(np.linalg.norm(v))
    if not MIN_GRAVITY <= norm <= MAX_GRAVITY:
        return (f"|g| = {norm:g} m/s² is outside the plausible range "
                f"[{MIN_GRAVITY:g}, {MAX_GRAVITY:g}] m/s²")
    if any_direction:
        d = np.asarray(down, dtype=np.float64)
        if float(v @ d) <= 0.0:
            return ("gravity must pull the platform away from the exit plane (a positive "
                    "component towards the platform), or the cables cannot hold it")
        return None
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(v[2]) / norm))))
    if tilt > GRAVITY_TILT_DEG:
        return (f"gravity {v.tolist()} leans {tilt:.0f}° from +Z (down, by the conventions; "
                f"at most {GRAVITY_TILT_DEG:g}°); a crane set up otherwise says "
                "gravity_any_direction = true")
    return None


__all__ = ["HW", "MODEL", "SCENARIO", "SOLVER", "STUDY", "Range", "Ranges", "Spec",
           "array_problem", "entry_range", "generic", "gravity_problem", "lookup"]
